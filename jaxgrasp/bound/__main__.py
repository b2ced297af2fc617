"""``python -m jaxgrasp.bound``."""

import sys

from jaxgrasp.bound.cli import main

sys.exit(main())

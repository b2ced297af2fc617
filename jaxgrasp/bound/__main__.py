"""``python -m jaxgrasp.bound``."""

import sys

from jaxgrasp.cli.bound import main

sys.exit(main())

"""``python -m jaxgrasp.reference``: the reference's timing table (:mod:`jaxgrasp.cli.reference`)."""

import sys

from jaxgrasp.cli.reference import main

sys.exit(main())

"""``python -m jaxgrasp.reference``: the reference's timing table (:mod:`.benchmark`)."""

import sys

from jaxgrasp.reference.benchmark import main

sys.exit(main())

"""``python -m jaxgrasp.sweep``: a sweep over scenario fields (:func:`jaxgrasp.cli.sweep.main`)."""

import sys

from jaxgrasp.cli.sweep import main

if __name__ == "__main__":
    sys.exit(main())

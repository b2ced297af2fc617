"""``python -m jaxgrasp.path``: paths from poses (``fit``) (:func:`jaxgrasp.cli.path.main`)."""

import sys

from jaxgrasp.cli.path import main

if __name__ == "__main__":
    sys.exit(main())

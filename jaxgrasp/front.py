"""``python -m jaxgrasp.front``: the time-squeeze-force front (:func:`jaxgrasp.cli.front.main`)."""

import sys

from jaxgrasp.cli.front import main

if __name__ == "__main__":
    sys.exit(main())

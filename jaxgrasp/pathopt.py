"""``python -m jaxgrasp.pathopt``: path optimisation (:func:`jaxgrasp.cli.pathopt.main`)."""

import sys

from jaxgrasp.cli.pathopt import main

if __name__ == "__main__":
    sys.exit(main())

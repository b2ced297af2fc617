"""``python -m jaxgrasp.solve``: one plan, its check and its JSON (:func:`jaxgrasp.cli.solve.main`)."""

import sys

from jaxgrasp.cli.solve import main

if __name__ == "__main__":
    sys.exit(main())

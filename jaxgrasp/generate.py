"""``python -m jaxgrasp.generate``: generated scenario sets (:func:`jaxgrasp.cli.generate.main`)."""

import sys

from jaxgrasp.cli.generate import main

if __name__ == "__main__":
    sys.exit(main())

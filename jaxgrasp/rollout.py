"""``python -m jaxgrasp.rollout``: a plan simulated in the cell (:func:`jaxgrasp.cli.rollout.main`)."""

import sys

from jaxgrasp.cli.rollout import main

if __name__ == "__main__":
    sys.exit(main())

"""``python -m jaxgrasp.campaign``: the paper's campaign (:func:`jaxgrasp.cli.campaign.main`)."""

import sys

from jaxgrasp.cli.campaign import main

if __name__ == "__main__":
    sys.exit(main())

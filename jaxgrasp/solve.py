"""``python -m jaxgrasp.solve``: one plan, its check and its JSON (:func:`jaxgrasp.cli.solve.main`)."""

from jaxgrasp.cli.common import exit_process
from jaxgrasp.cli.solve import main

if __name__ == "__main__":
    exit_process(main())

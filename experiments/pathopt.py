"""Path optimisation through the differentiable solve: a thin driver of :mod:`jaxgrasp.studies.pathopt`.

    python experiments/pathopt.py SCENARIO [--steps K] [--out DIR] ...   (the same arguments)

The function and the command line live in the package (``python -m jaxgrasp.pathopt``);
``benchmarks/pathopt.py`` measures them on 3D1 and 6D1.
"""

import sys

from jaxgrasp.cli.pathopt import main

if __name__ == "__main__":
    sys.exit(main())

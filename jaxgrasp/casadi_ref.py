"""The CasADi + IPOPT reference under its old name: a re-export of :mod:`jaxgrasp.reference`.

``python -m jaxgrasp.casadi_ref`` runs the reference's timing table, as
``python -m jaxgrasp.reference`` does.
"""

from jaxgrasp.reference import *  # noqa: F401,F403
from jaxgrasp.reference import __all__  # noqa: F401
from jaxgrasp.reference import main as _main

if __name__ == "__main__":
    import sys

    sys.exit(_main())

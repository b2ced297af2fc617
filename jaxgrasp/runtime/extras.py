"""Optional dependencies: importing one that is missing names the pip extra that installs it.

The core install plans with the JAX solver; ``[sim]`` adds MuJoCo and MJX (the rollouts),
``[reference]`` adds CasADi (the IPOPT reference), ``[test]`` everything the suite needs.
"""

from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtra(ImportError):
    """An optional dependency is not importable; the one-line message names the extra."""


def require(module: str, extra: str, what: str) -> ModuleType:
    """``module`` imported, or :class:`MissingExtra` saying that ``what`` needs
    ``pip install 'jaxgrasp[extra]'``.

    >>> mujoco = require("mujoco", "sim", "jaxgrasp.sim")
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{what} needs {module!r}, which is not importable ({exc}): "
                           f"pip install 'jaxgrasp[{extra}]'") from None


__all__ = ["MissingExtra", "require"]

"""SciPy's LAPACK and BLAS Cython modules for jaxlib's CPU kernels, without ``scipy.linalg``.

The first call of an exported program initialises jaxlib's LAPACK kernels, which import
``scipy.linalg.cython_blas`` and ``cython_lapack`` for their routines; importing those the
usual way imports all of ``scipy.linalg`` first (and through it ``numpy.f2py``), ~0.3 s of a
warm ``solve`` that uses none of it (``benchmarks/end_to_end.py``). :func:`preload` loads the
two extension modules alone.
"""

from __future__ import annotations

import sys
from pathlib import Path


def preload() -> None:
    """Load ``scipy.linalg.cython_blas`` and ``cython_lapack`` as bare extension modules,
    unless ``scipy.linalg`` is imported already; a later ``import scipy.linalg`` imports the
    package as usual. Nothing where SciPy or the modules are not found."""
    if "scipy.linalg" in sys.modules or "scipy.linalg.cython_lapack" in sys.modules:
        return
    import importlib.machinery
    import importlib.util

    try:
        spec = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return
    if spec is None or not spec.submodule_search_locations:
        return
    folder = Path(next(iter(spec.submodule_search_locations))) / "linalg"
    for name in ("cython_blas", "cython_lapack"):
        full = f"scipy.linalg.{name}"
        paths = [folder / f"{name}{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
        path = next((q for q in paths if q.is_file()), None)
        if path is None or full in sys.modules:
            return
        mod_spec = importlib.util.spec_from_file_location(full, path)
        if mod_spec is None or mod_spec.loader is None:
            return
        module = importlib.util.module_from_spec(mod_spec)
        sys.modules[full] = module
        try:
            mod_spec.loader.exec_module(module)
        except ImportError:
            del sys.modules[full]
            return


__all__ = ["preload"]

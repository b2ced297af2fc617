"""jaxgrasp: force- and time-optimal planning for dual-arm unilateral cooperative grasping.

Importing the package switches JAX to float64 (``jax_enable_x64``): every model function,
the solver and the tests work in double precision. It also points JAX's persistent
compilation cache at jaxgrasp's cache folder (:mod:`jaxgrasp.runtime.programs`;
``JAXGRASP_CACHE_DIR=""`` turns it off).
"""

import os as _os

# XLA's CPU intra-op (Eigen) thread pool can wedge when batched LAPACK kernels (the vmapped
# 6x6 solves of J^-1 xi, Cholesky factors) run concurrently and each waits on sub-tasks
# queued to the same, full pool: on this 2-core machine the fine-grid check hung after a
# few plans. Keeping those kernels single-threaded removes the deadlock; set XLA_FLAGS
# yourself before importing jaxgrasp to override.
if "xla_cpu_multi_thread_eigen" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from jaxgrasp.runtime import counters as _counters  # noqa: E402

_counters.install_from_environment()  # JAXGRASP_COMPILE_STATS: what this process compiles

from jaxgrasp.runtime import programs as _programs  # noqa: E402

# JAX decides at a process's first compilation whether its persistent cache is in use: on
# before any of jaxgrasp's programs (the IK grid, the certificate) compiles, so that a later
# process loads every one of them (the warm solve of benchmarks/end_to_end.py)
_programs.enable_persistent_cache()

from jaxgrasp.runtime.provenance import package_version as _package_version  # noqa: E402
from jaxgrasp.runtime.provenance import provenance  # noqa: E402
from jaxgrasp.model.scenario import Scenario, ScenarioError, load_scenario  # noqa: E402


def plan(scenario, variant: str = "const", **options):
    """Plan one motion with the JAX solver and re-check it on the fine grid:
    :func:`jaxgrasp.planning.planner.plan` (imported on first use)."""
    from jaxgrasp.planning.planner import plan as _plan

    return _plan(scenario, variant, **options)


__version__: str = _package_version()
"""Version of jaxgrasp (installed metadata, or the source tree's pyproject.toml)."""

__all__ = ["Scenario", "ScenarioError", "__version__", "load_scenario", "plan", "provenance"]

"""Bounds on every solve, one setting for both back ends, so no solve can run unbounded.

IPOPT (jaxgrasp.reference) stops at ``max_iterations`` iterations or ``time_limit_s``
seconds (both its CPU time and its wall time: ``max_cpu_time``, ``max_wall_time``) and
returns its last iterate with status ``max_iterations`` or ``time_limit``. The JAX solver
runs inside one compiled loop, which cannot watch a clock; it is bounded by its iteration
limits alone (:class:`jaxgrasp.nlp.SolverConfig` ``max_outer`` outer iterations of at
most ``max_inner`` Newton steps each, after at most two PBM phases of ``pbm_budget`` Newton
steps), and reports ``max_iterations`` when it reaches them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

IPOPT_STATUS: dict[str, str] = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "converged",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Maximum_CpuTime_Exceeded": "time_limit",
    "Maximum_WallTime_Exceeded": "time_limit",
}
"""IPOPT return statuses -> the project's status labels (any other one is "failed")."""


@dataclasses.dataclass(frozen=True)
class SolveLimits:
    """Iteration and time limits of a solve (IPOPT) and the JAX solver's iteration limits."""

    max_iterations: int = 3000
    """IPOPT iterations (ipopt.max_iter)."""
    time_limit_s: float = 600.0
    """s, IPOPT CPU time and wall time (ipopt.max_cpu_time, ipopt.max_wall_time)."""
    max_outer: int = 80
    """JAX solver: outer (multiplier) iterations (SolverConfig.max_outer)."""
    max_inner: int = 100
    """JAX solver: Newton steps per outer iteration (SolverConfig.max_inner)."""

    def __post_init__(self):
        for name in ("max_iterations", "max_outer", "max_inner"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"SolveLimits.{name} = {v!r}: expected an integer >= 1")
        t = self.time_limit_s
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (t > 0 and t < float("inf")):
            raise ValueError(f"SolveLimits.time_limit_s = {t!r}: expected a finite number > 0")

    def ipopt_options(self) -> dict[str, Any]:
        """The nlpsol options that impose these limits on IPOPT."""
        return {"ipopt.max_iter": int(self.max_iterations),
                "ipopt.max_cpu_time": float(self.time_limit_s),
                "ipopt.max_wall_time": float(self.time_limit_s)}

    def solver_config(self, cfg=None):
        """``cfg`` (default SolverConfig()) with the JAX iteration limits of this setting."""
        from jaxgrasp.nlp import SolverConfig

        cfg = SolverConfig() if cfg is None else cfg
        return dataclasses.replace(cfg, max_outer=self.max_outer, max_inner=self.max_inner)


DEFAULT_LIMITS = SolveLimits()
"""The limits every solve uses unless given others."""

__all__ = ["IPOPT_STATUS", "SolveLimits", "DEFAULT_LIMITS"]

"""The minimal friction coefficient of a path, certified: bisection on the feasibility SOCP."""

from __future__ import annotations

import math
from typing import Any

from jaxgrasp.bound.grid import DEFAULT_GRID, Grid, _grid_for
from jaxgrasp.bound.socp import feasible
from jaxgrasp.model.scenario import Scenario


def min_mu(scn: Scenario, grid: int | Grid = DEFAULT_GRID, *, lo: float = 1e-3, hi: float = 2.0,
           tol: float = 1e-5) -> tuple[float, float]:
    """Smallest raw mu for which some motion holds the box on this path (any speed), by
    bisection on the feasibility SOCP; below it clarabel certifies infeasibility.

    The pad wrench coefficients do not depend on mu, so the grid is evaluated once.
    Returns (mu_min, total clarabel time); mu_min is inf when ``hi`` is infeasible.
    """
    g = _grid_for(scn, grid)
    spent = 0.0

    def ok(mu):
        nonlocal spent
        f, t, _ = feasible(scn.replace(mu=mu), g)
        spent += t
        return f

    if not ok(hi):
        return math.inf, spent
    if ok(lo):
        return lo, spent
    # holding the box at rest at the ends usually decides it (3D1: both give 0.2204): a
    # bracket of +-0.1 % around the static certificate's mu saves most bisection steps
    from jaxgrasp.model.certificate import static_certificate

    mu_rest = float(static_certificate(scn).mu_needed)
    if math.isfinite(mu_rest) and lo < mu_rest * (1 - 1e-3) and mu_rest * (1 + 1e-3) < hi:
        if ok(mu_rest * (1 + 1e-3)):
            hi = mu_rest * (1 + 1e-3)
            if not ok(mu_rest * (1 - 1e-3)):
                lo = mu_rest * (1 - 1e-3)
        else:
            lo = mu_rest * (1 + 1e-3)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi, spent


def sweep_min_mu(scn: Scenario, grid: int = DEFAULT_GRID, tol: float = 1e-5) -> dict[str, Any]:
    """For the sweep (called by its lead, not from here): the SOCP's minimal mu of ``scn``,
    the same for both variants (f_p = fp_max is always best for feasibility), whatever mu
    range is swept. No plan exists below it, so an NLP bisection needs only
    [min_mu_bound, first feasible swept mu]; on 3D1 the NLP's own minimum lies within 2e-3
    of it (tests/test_bound.py::test_min_mu_matches_sweep)."""
    m, t = min_mu(scn, grid, tol=tol)
    return {"min_mu_bound": m if math.isfinite(m) else None, "grid": int(grid), "solve_time_s": t}

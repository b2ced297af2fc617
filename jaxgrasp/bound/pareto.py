"""The bound's own time-squeeze front: one minimum-time SOCP per cap on f_p."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxgrasp.bound.grid import DEFAULT_GRID, Grid, _grid_for
from jaxgrasp.bound.program import _Layout
from jaxgrasp.bound.socp import min_time
from jaxgrasp.model.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class FrontPoint:
    """One point of the bound's time-squeeze front: the least t_e with f_p <= fp_max."""

    fp_max: float
    """N, the epsilon of the epsilon-constraint f_p(t) <= fp_max (both variants)."""
    t_e: float
    """s, minimum-time bound under it (inf when no motion holds the box)."""
    slope: float
    """s/N, d t_e / d fp_max from the duals of the fp_max rows (<= 0)."""
    status: str


def front(scn: Scenario, fp_max_values, grid: int | Grid = DEFAULT_GRID) -> list[FrontPoint]:
    """The bound's own Pareto front of t_e against the squeeze-force cap f_p,max:
    one minimum-time SOCP per cap, on one grid (the model data do not depend on fp_max).

    A cap on f_p(t) binds both variants alike (f_p = cap is always best for the contact
    rows), so this front lies below both NLP fronts. The slope is the sensitivity of the
    optimal value to the right-hand side of the fp_max rows, -sum of their duals.
    """
    g = _grid_for(scn, grid)
    out = []
    for cap in fp_max_values:
        sc = scn.replace(fp_max=float(cap))
        sol, _, _, prog = min_time(sc, g, "vary")
        if sol.status != "optimal":
            out.append(FrontPoint(float(cap), math.inf if sol.status == "infeasible" else math.nan,
                                  math.nan, sol.status))
            continue
        slope = -float(np.sum(sol.y[prog.offsets()["fp_max"]]))
        out.append(FrontPoint(float(cap), float(np.sum(g.ds * sol.x[_Layout(g.n, g.n + 1).tau])), slope, "optimal"))
    return out

"""One clarabel solve of the program, its status, and the re-checked Farkas certificate of
an infeasible one; the feasibility and minimum-time SOCPs."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import clarabel
import numpy as np

from jaxgrasp.bound.grid import Grid
from jaxgrasp.bound.program import Variant, _build, _check, _Layout, _Program
from jaxgrasp.model.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class Certificate:
    """clarabel's proof of primal infeasibility, y in K* with A'y = 0 and rhs'y < 0, re-checked."""

    rhs_dot_y: float
    """rhs' y / ||y|| (< 0 for a valid certificate)."""
    residual: float
    """||A' y|| / ||y|| (~0 for a valid certificate)."""
    cone_residual: float
    """Distance of y / ||y|| from the dual cone K* (~0 for a valid certificate)."""
    s: float
    """Path parameter of the contact row with the largest weight in y."""
    row: str
    """That row's family: cone_left, cone_right, torsion_left or torsion_right."""

    @property
    def valid(self) -> bool:
        tol = 1e-6 * max(1.0, -self.rhs_dot_y)
        return bool(self.rhs_dot_y < 0 and self.residual < tol and self.cone_residual < tol)


@dataclasses.dataclass(frozen=True)
class _Solve:
    status: str
    x: np.ndarray
    y: np.ndarray
    slack: np.ndarray
    obj: float
    time_s: float
    raw: str


_OPTIMAL = {"Solved", "AlmostSolved"}
_INFEASIBLE = {"PrimalInfeasible", "AlmostPrimalInfeasible"}


CLARABEL_TOL = 1e-7
"""Relative and absolute gap tolerance: at clarabel's default 1e-8 the bound SOCPs end
AlmostSolved after twice the iterations; 1e-7 of t_e is far below the discretisation error."""


def _solve(P, q, A, rhs, cones) -> _Solve:
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_rel = st.tol_gap_abs = CLARABEL_TOL
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(P, q, A, rhs, cones, st).solve()
    dt = time.perf_counter() - t0
    raw = str(sol.status).split(".")[-1]
    status = "optimal" if raw in _OPTIMAL else "infeasible" if raw in _INFEASIBLE else "failed"
    return _Solve(status, np.asarray(sol.x), np.asarray(sol.z), np.asarray(sol.s), float(sol.obj_val), dt, raw)


def _dual_cone_residual(prog: _Program, y: np.ndarray) -> float:
    """How far y is from K* (zero cone: free; R+: y >= 0; SOC: ||y_1:|| <= y_0)."""
    worst, i = 0.0, 0
    for kind, m, _, _, _ in prog.blocks:
        w = y[i:i + m]
        if kind == "nonneg":
            worst = max(worst, float(np.max(-w, initial=0.0)))
        elif kind.startswith("soc"):
            v = w.reshape(-1, int(kind[3:]))
            worst = max(worst, float(np.max(np.linalg.norm(v[:, 1:], axis=1) - v[:, 0], initial=0.0)))
        i += m
    return worst


def _certificate(A, rhs, prog: _Program, grid: Grid, y: np.ndarray) -> Certificate:
    """Re-check clarabel's Farkas vector y and locate it on the path."""
    ny = max(np.linalg.norm(y), 1e-300)
    res = float(np.linalg.norm(A.T @ y) / ny)
    val = float(rhs @ y / ny)
    cone_res = _dual_cone_residual(prog, y) / ny
    # heaviest tagged block entry -> its constraint point
    best, where = -1.0, ("", 0.0)
    for tag, sl in prog.offsets().items():
        if not tag.startswith(("cone", "torsion")):
            continue                                  # locate the proof on the contact rows
        w = np.abs(y[sl])
        if w.size == 0 or w.max() <= best:
            continue
        best = float(w.max())
        i = int(w.argmax())
        m = grid.n + 1
        if tag.startswith("cone"):
            s = grid.s_points[i // 3]
        elif tag.startswith("torsion"):
            s = grid.s_points[i % m]
        else:
            s = grid.s_points[i % m]
        where = (tag, float(s))
    return Certificate(rhs_dot_y=val, residual=res, cone_residual=cone_res, s=where[1], row=where[0])


def feasible(scn: Scenario, grid: Grid) -> tuple[bool, float, Certificate | None]:
    """Whether some motion at any speed meets every contact row on the grid (the pure
    feasibility SOCP, b = 0 allowed; f_p = fp_max is always best, so both variants agree).
    Returns (feasible, clarabel time, certificate when infeasible)."""
    num = _check(scn, "const")
    P, q, A, rhs, cones, _lay, prog = _build(grid, num, "const", timed=False)
    sol = _solve(P, q, A, rhs, cones)
    if sol.status == "infeasible":
        return False, sol.time_s, _certificate(A, rhs, prog, grid, sol.y)
    if sol.status == "failed":
        raise RuntimeError(f"{scn.source}: feasibility SOCP failed ({sol.raw})")
    return True, sol.time_s, None


def min_time(scn: Scenario, grid: Grid, variant: Variant = "const", f_fixed: float | None = None,
             weights: np.ndarray | None = None) -> tuple[_Solve, Any, _Layout, _Program]:
    """One timed SOCP: min sum w_k dt_k (w = 1: the minimum time)."""
    num = _check(scn, variant)
    P, q, A, rhs, cones, lay, prog = _build(grid, num, variant, timed=True, f_fixed=f_fixed, weights=weights)
    return _solve(P, q, A, rhs, cones), (A, rhs), lay, prog

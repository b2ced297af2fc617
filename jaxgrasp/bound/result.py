"""The bound of one scenario and variant: :func:`bound` and its :class:`BoundResult`, with
the binding constraint families read from the duals."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxgrasp.bound.grid import _JOINTS, DEFAULT_GRID, Grid, _grid_for
from jaxgrasp.bound.objective import _const_objective, _vary_objective
from jaxgrasp.bound.program import Variant, _b_max, _check, _Program
from jaxgrasp.bound.socp import Certificate, _certificate, _Solve, feasible, min_time
from jaxgrasp.model.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class BoundResult:
    """The SOCP bound of one scenario and variant (SI units)."""

    status: str
    """'optimal', 'infeasible' (no plan at any speed on this path, with ``certificate``) or 'failed'."""
    message: str
    """One line: what decided the status."""
    variant: str
    grid: int
    """Nodes of the s-grid."""
    mu: float
    """Raw friction coefficient of the scenario (mu* = safety mu in the constraints)."""
    t_e: float
    """s, lower bound on the NLP's minimal time (no weights); inf when infeasible."""
    objective: float
    """Lower bound on the NLP's J = int (1 + k1 f_p + k2 u'u) dt (k2 term dropped)."""
    s: np.ndarray
    """(n,) nodes."""
    b: np.ndarray
    """(n,) s_dot^2 of the minimum-time profile at the nodes (1/s^2)."""
    b_max: np.ndarray
    """(n,) joint-speed ceiling min_i qdot_max_i^2 / q_i'(s)^2 at the nodes (1/s^2; inf: none)."""
    a: np.ndarray
    """(n - 1,) s_ddot on each segment (1/s^2)."""
    s_points: np.ndarray
    """(n + 1,) contact constraint points (0, midpoints, 1)."""
    f_p: np.ndarray
    """(n + 1,) N, f_p of the minimum-time solution at the constraint points."""
    binding: dict[str, list[list[float]]]
    """Where each constraint family binds on the minimum-time profile: name -> [s_lo, s_hi]
    ranges (joint_left_3, cone_right, torsion_left, fp_max, ...)."""
    solve_time_s: float
    """Total clarabel time of every SOCP solved for this result."""
    n_solves: int
    certificate: Certificate | None = None
    """Farkas certificate when status is 'infeasible'."""
    f_p_objective: float = float("nan")
    """N, const: f_p of the best point of the J branch and bound."""

    def to_json(self) -> dict[str, Any]:
        """The record of the command line (``--json``)."""
        out = {"status": self.status, "message": self.message, "variant": self.variant, "grid": self.grid,
               "mu": self.mu, "t_e": self.t_e, "objective": self.objective,
               "solve_time_s": self.solve_time_s, "n_solves": self.n_solves, "binding": self.binding,
               "profiles": {"s": self.s.tolist(), "b": self.b.tolist(), "b_max": self.b_max.tolist(), "a": self.a.tolist(),
                            "s_points": self.s_points.tolist(), "f_p": self.f_p.tolist()}}
        if self.certificate is not None:
            out["certificate"] = dataclasses.asdict(self.certificate)
        return out


def _ranges(s: np.ndarray, mask: np.ndarray, ds: float) -> list[list[float]]:
    """Merge the masked points of ``s`` into [lo, hi] ranges (gaps > 1.5 ds split them)."""
    pts = np.sort(s[mask])
    if pts.size == 0:
        return []
    out, lo, prev = [], pts[0], pts[0]
    for v in pts[1:]:
        if v - prev > 1.5 * ds:
            out.append([float(lo), float(prev)])
            lo = v
        prev = v
    out.append([float(lo), float(prev)])
    return out


def _binding(sol: _Solve, prog: _Program, grid: Grid, num: dict, variant: Variant) -> dict[str, list]:
    """Active constraint families of an optimal solution: a row is active where its dual
    exceeds its slack (strict complementarity at the interior-point solution: the active
    rows have slack ~ mu / dual, the inactive ones a dual ~ mu / slack)."""
    offs = prog.offsets()
    sl, y = sol.slack, sol.y
    ds = float(grid.ds.max())
    m = grid.n + 1
    out: dict[str, list] = {}
    for side in ("left", "right"):
        z, w = sl[offs[f"cone_{side}"]].reshape(m, 3), y[offs[f"cone_{side}"]].reshape(m, 3)
        gap = z[:, 0] - np.hypot(z[:, 1], z[:, 2])
        out[f"cone_{side}"] = _ranges(grid.s_points, w[:, 0] > gap, ds)
        z, w = sl[offs[f"torsion_{side}"]].reshape(2, m), y[offs[f"torsion_{side}"]].reshape(2, m)
        out[f"torsion_{side}"] = _ranges(grid.s_points, (w > z).any(0), ds)
    s_all, j_all = [], []
    for tag, where, dq in (("joint_nodes", grid.s, grid.dq_nodes), ("joint_points", grid.s_points, grid.dq_points)):
        bmax, joint = _b_max(dq, num["qdot_max"])
        fin = np.isfinite(bmax)
        act = np.zeros(len(where), bool)
        act[fin] = y[offs[tag]] > sl[offs[tag]]
        act[[0, -1]] = False
        s_all.append(where[act])
        j_all.append(joint[act])
    s_all, j_all = np.concatenate(s_all), np.concatenate(j_all)
    for j, name in enumerate(_JOINTS):
        r = _ranges(s_all, j_all == j, ds)
        if r:
            out[name] = r
    for tag in ("fp_min", "fp_max"):
        if tag in offs:
            a = y[offs[tag]] > sl[offs[tag]]
            out[tag] = (_ranges(grid.s_points, a, ds) if variant == "vary" else ([[0.0, 1.0]] if a.any() else []))
    return {k: v for k, v in out.items() if v}


def bound(scn: Scenario, variant: str = "const", grid: int | Grid = DEFAULT_GRID, *,
          objective: bool = True, j_rtol: float = 1e-4, max_solves: int = 40) -> BoundResult:
    """The SOCP lower bounds on t_e* and J* of ``scn`` (module docstring).

    ``objective=False`` skips the J bound (its extra SOCPs). Raises ValueError for bad input
    (unknown variant, non-finite numbers, an unreachable path); an infeasible problem is a
    result with status 'infeasible', never an exception.
    """
    num = _check(scn, variant)
    g = _grid_for(scn, grid)
    n = g.n
    nan_n = np.full(n, np.nan)
    bmax = _b_max(g.dq_nodes, num["qdot_max"])[0]

    def empty(status, message, t_e, spent, solves, cert=None):
        return BoundResult(status=status, message=message, variant=variant, grid=n, mu=num["mu"],
                           t_e=t_e, objective=t_e, s=g.s, b=nan_n, b_max=bmax, a=nan_n[:-1], s_points=g.s_points,
                           f_p=np.full(n + 1, np.nan), binding={}, solve_time_s=spent, n_solves=solves,
                           certificate=cert)

    for where, dq in ((g.s[1:-1], g.dq_nodes[1:-1]), (g.s_points[1:-1], g.dq_points[1:-1])):
        ceil, joint = _b_max(dq, num["qdot_max"])
        if (ceil <= 0.0).any():
            i = int(np.flatnonzero(ceil <= 0.0)[0])
            return empty("infeasible", f"{_JOINTS[joint[i]]} must move at s = {where[i]:.4g} but its "
                         f"qdot_max is {num['qdot_max'][joint[i] % 6]:g} rad/s: the path cannot be "
                         "travelled in finite time", math.inf, 0.0, 0)
    ok, spent, cert = feasible(scn, g)
    if not ok:
        msg = (f"no motion at any speed holds the box (clarabel certificate: {cert.row} at s = {cert.s:.4g}, "
               f"rhs'y = {cert.rhs_dot_y:.3g}, |A'y| = {cert.residual:.1e})")
        return empty("infeasible", msg, math.inf, spent, 1, cert)
    sol, (A, rhs), lay, prog = min_time(scn, g, variant)
    spent += sol.time_s
    solves = 2
    if sol.status == "infeasible":
        cert = _certificate(A, rhs, prog, g, sol.y)
        msg = (f"the box can be held only at rest somewhere (joint-speed limits or contact rows force "
               f"s_dot = 0; clarabel certificate: {cert.row} at s = {cert.s:.4g})")
        return empty("infeasible", msg, math.inf, spent, solves, cert)
    if sol.status == "failed":
        return empty("failed", f"clarabel ended {sol.raw}", math.nan, spent, solves)
    x = sol.x
    b = np.maximum(x[lay.b], 0.0)
    a = x[lay.a]
    f = x[lay.f] if variant == "vary" else np.full(n + 1, x[lay.f][0])
    t_e = float(np.sum(g.ds * x[lay.tau]))
    J, f_obj = math.nan, math.nan
    if objective:
        if variant == "const":
            J, f_obj, k, dt = _const_objective(scn, g, num, t_e, j_rtol, max_solves)
        else:
            J, dt = _vary_objective(scn, g, num, g.ds * x[lay.tau])
            k = 1
        spent += dt
        solves += k
    return BoundResult(status="optimal", message=f"clarabel {sol.raw}", variant=variant, grid=n, mu=num["mu"],
                       t_e=t_e, objective=float(J), s=g.s, b=b, b_max=bmax, a=a, s_points=g.s_points, f_p=f,
                       binding=_binding(sol, prog, g, num, variant), solve_time_s=spent, n_solves=solves,
                       f_p_objective=float(f_obj))

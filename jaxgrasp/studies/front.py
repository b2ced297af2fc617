"""The time--squeeze-force Pareto front by an epsilon-constraint on f_p,max.

    python -m jaxgrasp.front SCENARIO [--variant const|vary] [--fp-max LO:HI:N] [--N 100]
        [--points 4] [--node-only] [--grid 500] [--json OUT.json] [--plot OUT.png]

For each cap eps on the internal force, f_p(t) <= eps, the plan of least time is solved
(the scenario's cost with k1 = 0: J = integral of 1 + k2 u'u, so J* = t_e* up to the small
jerk term), one JAX solve per cap through one compiled program. The front's slope dJ*/d eps
comes from the plan itself: by the envelope theorem it is minus the sum of the (SI)
multipliers of the rows f_p - f_p,max <= 0, and it is checked against the central finite
difference of the neighbouring points. The convex bound's own front
(:func:`jaxgrasp.bound.front`, the jerk limits dropped) lies below it and is drawn beside it.
Caps below the least force that holds the box at rest are answered ``infeasible`` at once.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxgrasp.ocp.problem import N_JOINT, N_NOSLIP, OCPOptions
from jaxgrasp.model.scenario import Scenario

FP_MAX_ROW = 9
"""Index of the f_p - f_p,max row among the no-slip rows of one constraint point
(:func:`jaxgrasp.model.friction.no_slip_from_local`)."""


@dataclasses.dataclass(frozen=True)
class FrontRow:
    """One cap of the front."""

    fp_cap: float
    """N, the epsilon of the constraint f_p(t) <= fp_cap."""
    status: str
    t_e: float
    """s, the plan's final time (NaN unless converged)."""
    objective: float
    """J* = integral of 1 + k2 u'u dt (s)."""
    f_p_max: float
    """N, the plan's largest f_p."""
    slope: float
    """s/N, dJ*/d fp_cap from the plan's multipliers (<= 0)."""
    slope_fd: float
    """s/N, the central finite difference of J* between the neighbouring caps (NaN at the
    ends or next to a cap that did not converge)."""
    bound_t_e: float
    """s, the convex bound's least time under this cap (NaN when not computed)."""


def cap_multiplier_sum(sol) -> float:
    """Sum of the SI multipliers of every f_p <= f_p,max row of a plan (s/N for a time cost)."""
    from jaxgrasp.ocp import problem

    node_in = np.asarray(problem.unscale_multipliers(sol.multipliers, sol.params, sol.options).node_in)
    M = sol.options.constraint_points
    per = N_NOSLIP + N_JOINT
    cols = [j * per + FP_MAX_ROW for j in range(M)]
    return float(node_in[:, cols].sum())


def pareto_front(scn: Scenario, caps, variant: str = "const", opts: OCPOptions | None = None,
                 grid: int = 0) -> list[FrontRow]:
    """The front at the caps (ascending): one least-time plan per cap, its slope from the
    multipliers and by finite differences, and (``grid`` > 0) the convex bound's front."""
    from jaxgrasp.planning import planner
    from jaxgrasp.model.certificate import static_certificate

    caps = sorted(float(c) for c in caps)
    opts = opts or OCPOptions(variant=variant)
    opts = dataclasses.replace(opts, variant=variant)
    from jaxgrasp.model import arms

    scn = arms.ensure_ik(scn)
    base = scn.replace(k1=0.0)
    rows = []
    for cap in caps:
        sc = base.replace(fp_max=cap)
        if float(sc.fp_min) >= cap:
            rows.append(dict(fp_cap=cap, status="invalid", t_e=math.nan, objective=math.nan,
                             f_p_max=math.nan, slope=math.nan))
            continue
        if static_certificate(sc, opts.eps).infeasible:
            rows.append(dict(fp_cap=cap, status="infeasible", t_e=math.nan, objective=math.nan,
                             f_p_max=math.nan, slope=math.nan))
            continue
        sol = planner.solve_ocp(sc, opts)
        ok = sol.converged
        rows.append(dict(fp_cap=cap, status=sol.status_enum.label, t_e=float(sol.t_e) if ok else math.nan,
                         objective=float(sol.objective) if ok else math.nan,
                         f_p_max=float(np.max(np.asarray(sol.x)[:, 1])) if ok else math.nan,
                         slope=-cap_multiplier_sum(sol) if ok else math.nan))
    J = np.array([r["objective"] for r in rows])
    for i, r in enumerate(rows):
        fd = math.nan
        if 0 < i < len(rows) - 1 and np.isfinite(J[i - 1]) and np.isfinite(J[i + 1]):
            fd = float((J[i + 1] - J[i - 1]) / (caps[i + 1] - caps[i - 1]))
        r["slope_fd"] = fd
    bounds = [math.nan] * len(caps)
    if grid > 0:
        from jaxgrasp import bound

        bounds = [p.t_e for p in bound.front(scn, caps, grid)]
    return [FrontRow(bound_t_e=float(b), **r) for r, b in zip(rows, bounds)]


def default_caps(scn: Scenario, n: int = 7, eps: float = 1e-3) -> list[float]:
    """n caps from 5 % above the force that holds the box at rest to the scenario's fp_max."""
    from jaxgrasp.model.certificate import static_certificate

    need = float(static_certificate(scn, eps).required_fp)
    hi = float(scn.fp_max)
    lo = min(1.05 * need, hi)
    return [float(c) for c in np.linspace(lo, hi, n)]


def plot_front(scn: Scenario, rows: list[FrontRow], variant: str, out) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    caps = np.array([r.fp_cap for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.plot(caps, [r.t_e for r in rows], "o-", label=f"plans ({variant}, least time under the cap)")
    if any(np.isfinite(r.bound_t_e) for r in rows):
        ax.plot(caps, [r.bound_t_e for r in rows], "s--", label="convex bound (jerk limits dropped)")
    for r in rows:   # the multiplier slope as a short tangent at each plan
        if np.isfinite(r.slope) and np.isfinite(r.t_e):
            d = 0.04 * (caps.max() - caps.min() + 1e-9)
            ax.plot([r.fp_cap - d, r.fp_cap + d], [r.t_e - d * r.slope, r.t_e + d * r.slope], "k-", lw=1)
    ax.set(xlabel="cap on the internal force f_p,max [N]", ylabel="t_e [s]",
           title=f"{scn.name}: time against squeeze force (black: slope from the multipliers)")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(out, dpi=110)
    plt.close(fig)

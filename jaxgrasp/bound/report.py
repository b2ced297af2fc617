"""A bound as text, a plan's gap to its bound, and the profile plot."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxgrasp.bound.result import BoundResult
from jaxgrasp.model.scenario import Scenario


def plot_bound(scn: Scenario, res: BoundResult, out) -> None:
    """b(s) against the joint-speed ceiling, s_ddot(s) and f_p(s), binding ranges shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    ax[0].plot(res.s, res.b, label="b = s_dot^2 (bound)")
    ax[0].plot(res.s, np.where(np.isfinite(res.b_max), res.b_max, np.nan), "k:", label="joint-speed ceiling")
    ax[0].set(ylabel="1/s^2", ylim=(0, 1.2 * np.nanmax(res.b) if np.isfinite(res.b).any() else 1),
              title=f"{scn.name} {res.variant}: t_e >= {res.t_e:.4g} s, J >= {res.objective:.5g}")
    ax[0].legend(fontsize=8)
    ax[1].step(res.s[:-1], res.a, where="post")
    ax[1].set(ylabel="s_ddot [1/s^2]")
    ax[2].plot(res.s_points, res.f_p)
    ax[2].set(xlabel="s", ylabel="f_p [N]")
    colours = {"cone": "tab:red", "torsion": "tab:purple", "joint": "tab:green", "fp": "tab:orange"}
    for name, ranges in res.binding.items():
        c = colours[name.split("_")[0]]
        for lo, hi in ranges:
            ax[0].axvspan(lo - 1e-3, hi + 1e-3, color=c, alpha=0.15, lw=0)
    ax[0].text(0.01, 0.02, "shaded: green joint speed, red cone, purple torsion, orange f_p bound",
               transform=ax[0].transAxes, fontsize=7)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def format_result(scn: Scenario, res: BoundResult, mu_min: float | None) -> str:
    """The lines the command line prints."""
    lines = [f"{scn.name}  variant={res.variant}  grid={res.grid}  mu={res.mu:g}",
             f"status: {res.status} ({res.message})"]
    if res.status == "optimal":
        lines += [f"  t_e bound (minimum time)            {res.t_e:12.6g} s",
                  f"  J bound (k2 term dropped)           {res.objective:12.6g}"]
        for name, ranges in res.binding.items():
            span = sum(hi - lo for lo, hi in ranges)
            first = ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in ranges[:4])
            more = f" (+{len(ranges) - 4} more)" if len(ranges) > 4 else ""
            lines.append(f"  binds: {name:<16s} {len(ranges):3d} ranges, span {span:.3f}: {first}{more}")
    if mu_min is not None:
        lines.append(f"  minimal mu (no plan below, certified) {mu_min:.5f}")
    lines.append(f"  {res.n_solves} SOCPs, clarabel {res.solve_time_s:.3f} s")
    return "\n".join(lines)


def gap_record(res: BoundResult, t_e: float, objective: float) -> dict[str, Any]:
    """A plan's gap to its bound: (t_e - t_bound) / t_bound and (J - J_bound) / J_bound."""
    rel = lambda v, lb: (v - lb) / lb if math.isfinite(lb) and lb > 0 else math.nan
    return {"status": res.status, "grid": res.grid, "t_e": res.t_e, "objective": res.objective,
            "gap_t_e": rel(float(t_e), res.t_e), "gap_objective": rel(float(objective), res.objective),
            "solve_time_s": res.solve_time_s}


def format_gap(rec: dict[str, Any]) -> str:
    """One line for a plan's gap record."""
    if rec["status"] != "optimal":
        return f"  SOCP bound: {rec['status']}"
    return (f"  SOCP bound (grid {rec['grid']}): t_e >= {rec['t_e']:.5g} s (plan {100 * rec['gap_t_e']:+.2f} %), "
            f"J >= {rec['objective']:.6g} (plan {100 * rec['gap_objective']:+.2f} %), "
            f"clarabel {rec['solve_time_s']:.2f} s")

"""What a command line reports about a solve: the final status, its one-line message, the
record of a certified-infeasible problem, and a warning for a grid too coarse to trust.

A solver's ``converged`` only says its KKT test passed at the constraint points; the plan is
also re-checked on a fine grid (jaxgrasp.ocp.verify). A converged plan that fails that check is
reported as ``converged_unverified`` (nonzero exit), so a too-coarse grid cannot pass as a plan.
"""

from __future__ import annotations

import math
from typing import Any

from jaxgrasp.model.certificate import StaticCertificate
from jaxgrasp.ocp.verify import VIOLATION_UNITS, Verification

MIN_SENSIBLE_N = 20
"""Fewer intervals than this leave the rows between the nodes unchecked by the solver (the
fine-grid check of 3D1 at N = 3 showed 0.12 N of friction-cone violation)."""

UNVERIFIED = "converged_unverified"


def verified_status(status: str, message: str, ver: Verification) -> tuple[str, str]:
    """(status, message) after the fine-grid check: ``converged`` that fails
    ``ver.within()`` becomes ``converged_unverified``, naming the worst group."""
    if status != "converged" or ver.within():
        return status, message
    key, val = ver.worst()
    return UNVERIFIED, (f"the solver converged but the fine-grid check ({ver.n_samples} instants) "
                        f"fails: {key} violated by {val:.3g} {VIOLATION_UNITS.get(key, '')}".rstrip())


def status_line(prog: str, status: str, message: str) -> str:
    """``prog: status: message`` without repeating a status the message already starts with."""
    return f"{prog}: {message}" if message.startswith(status) else f"{prog}: {status}: {message}"


def certified_record(scn, opts, solver: str, cert: StaticCertificate) -> dict[str, Any]:
    """The JSON of a certified-infeasible problem: what was asked, the status and the reason
    (no trajectories: there is no plan)."""
    return {
        "scenario": scn.name, "source": scn.source, "solver": solver, "variant": opts.variant,
        "formulation": opts.formulation, "N": opts.N, "constraint_points": opts.constraint_points,
        "status": "infeasible", "message": cert.reason,
        "certificate": {"s": cert.s, "row": cert.row, "pad": cert.pad,
                        "required_fp": cert.required_fp, "fp_max": cert.fp_max, "mu": cert.mu,
                        "mu_needed": cert.mu_needed if cert.mu_needed != float("inf") else None},
    }


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None, so a results file holds no NaN
    or Infinity (neither is JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def coarse_grid_warning(N: int) -> str | None:
    """A warning for N below :data:`MIN_SENSIBLE_N`, else None."""
    if N >= MIN_SENSIBLE_N:
        return None
    return (f"warning: N = {N} intervals is coarse (below {MIN_SENSIBLE_N}): the constraints "
            "hold at the constraint points only; the fine-grid check decides the status")


__all__ = ["MIN_SENSIBLE_N", "UNVERIFIED", "verified_status", "status_line", "certified_record",
           "coarse_grid_warning", "json_safe"]


METRIC_ROWS = [
    ("t_e", "t_e", "s"),
    ("f_p0", "f_p(0)", "N"),
    ("f_p_max", "f_p,max", "N"),
    ("f_p_mean", "f_p,med (time average)", "N"),
    ("max_speed", "max |r_dot|", "m/s"),
    ("max_accel", "max |r_ddot|", "m/s^2"),
    ("max_omega", "max |omega|", "rad/s"),
    ("max_omega_dot", "max |omega_dot|", "rad/s^2"),
    ("max_joint_speed_ratio", "max |q_dot|/qdot_max (fine grid)", "-"),
    ("objective", "objective", "-"),
]


def format_table(rec: dict[str, Any]) -> str:
    """The plan JSON ``rec`` as the commands' printed table: status, metrics, fine-grid violations."""
    lines = [f"{rec['scenario']}  variant={rec['variant']}  formulation={rec['formulation']}  "
             f"N={rec['N']}  points/interval={rec['constraint_points']}  solver={rec['solver']}",
             f"status: {rec['status']} ({rec['message']})"]
    for key, label, unit in METRIC_ROWS:
        lines.append(f"  {label:<36s} {rec[key]:12.5g} {unit}")
    lines.append("  fine-grid violations (max over %s instants):" % "4001")
    for k, v in rec["violations"].items():
        lines.append(f"    {k:<34s} {v:12.3g}")
    lines.append(f"  iterations {rec['iterations']}, solve {rec['solve_time_s']:.3f} s, "
                 f"compile/build {rec['compile_time_s']:.2f} s")
    return "\n".join(lines)

"""What a command line reports about a solve: the final status, its one-line message, the
record of a certified-infeasible problem, and a warning for a grid too coarse to trust.

A solver's ``converged`` only says its KKT test passed at the constraint points; the plan is
also re-checked on a fine grid (jaxgrasp.ocp.verify) and its point rows are bounded over the
whole motion (jaxgrasp.ocp.certify). ``converged`` is kept only for a certified plan; a
converged plan that fails the fine-grid check is ``converged_unverified``, and one that passes
it but whose certificate does not is ``converged_sampled`` (both a nonzero exit), so neither a
too-coarse grid nor a peak between the sampled instants can pass as a plan.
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

SAMPLED = "converged_sampled"
"""Converged and within the fine-grid check's tolerances, but not certified between the instants."""


def verified_status(status: str, message: str, ver: Verification) -> tuple[str, str]:
    """(status, message) after the fine-grid check and the certificate: ``converged`` that
    fails ``ver.within()`` becomes ``converged_unverified`` (naming the worst group); one that
    passes it but is not certified (``ver.certified``) becomes ``converged_sampled`` (naming
    the family whose bound is furthest above its tolerance, and where)."""
    if status != "converged":
        return status, message
    if not ver.within():
        key, val = ver.worst()
        return UNVERIFIED, (f"the solver converged but the fine-grid check ({ver.n_samples} instants) "
                            f"fails: {key} violated by {val:.3g} {VIOLATION_UNITS.get(key, '')}".rstrip())
    if ver.certified:
        return status, message
    cert = ver.certificate
    if cert is None:
        return SAMPLED, "the solver converged and the fine-grid check passes; no certificate was made"
    key, val = cert.worst()
    return SAMPLED, (f"the solver converged and the fine-grid check passes, but the certificate does not: "
                     f"{key} bounded by {val:.3g} {VIOLATION_UNITS.get(key, '')} above its limit on interval "
                     f"{cert.interval[key]} (sampled worst {cert.sampled[key]:.3g})")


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


__all__ = ["MIN_SENSIBLE_N", "UNVERIFIED", "SAMPLED", "verified_status", "status_line", "certified_record",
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
    cert = rec.get("certificate")
    if isinstance(cert, dict) and cert.get("kind") == "feasibility":
        lines.append(f"  certificate ({'certified' if cert['certified'] else 'NOT certified'}; worst row value over "
                     f"the whole motion, <= 0 within the limit):")
        lines.append(f"    {'family':<22s} {'bound':>12s} {'sampled':>12s} {'interval':>9s}")
        for k, f in cert["families"].items():
            lines.append(f"    {k:<22s} {f['bound']:12.4g} {f['sampled']:12.4g} {f['interval']:9d}  {f['unit']}")
        if "tightening" in cert:
            tg = cert["tightening"]
            lines.append(f"    tightened in {tg['rounds']} round(s): t_e {tg['t_e_untightened']:.6g} -> "
                         f"{tg['t_e']:.6g} s (+{100 * tg['price']:.3g} %)")
    lines.append(f"  iterations {rec['iterations']}, solve {rec['solve_time_s']:.3f} s, "
                 f"compile/build {rec['compile_time_s']:.2f} s")
    return "\n".join(lines)

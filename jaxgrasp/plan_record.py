"""The JSON record of one plan, and the two ways to make one (JAX solver, CasADi + IPOPT).

Shared by the command lines (``python -m jaxgrasp.solve``, the campaign) and the
experiments: the same keys for both back ends, with the fine-grid verification's metrics.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp import arms
from jaxgrasp.problem import OCPOptions
from jaxgrasp.verify import Verification, verify_plan


def plan_record(scn, opts: OCPOptions, *, solver: str, status: str, message: str, t_e, x, u,
                objective, iterations: int, solve_time_s: float, compile_time_s: float,
                extra: dict[str, Any] | None = None) -> tuple[dict[str, Any], Verification]:
    """The JSON object of one plan (same keys for the JAX solver and the CasADi reference)."""
    x = np.asarray(x)
    u = np.asarray(u)
    ver = verify_plan(scn, opts, t_e, x, u, objective)
    if opts.formulation == "full":
        q_left, q_right = x[:, 6:12], x[:, 12:18]
    else:
        ql, qr = jax.vmap(lambda a: arms.joint_path(scn, a))(jnp.clip(jnp.asarray(x[:, 0]), 0.0, 1.0))
        q_left, q_right = np.asarray(ql), np.asarray(qr)
    N = opts.N
    from jaxgrasp.provenance import provenance

    rec: dict[str, Any] = {
        "scenario": scn.name,
        "source": scn.source,
        "solver": solver,
        "jaxgrasp": provenance(),
        "variant": opts.variant,
        "formulation": opts.formulation,
        "N": N,
        "constraint_points": opts.constraint_points,
        "status": status,
        "message": message,
        **ver.metrics,
        "violations": ver.violations,
        "iterations": int(iterations),
        "solve_time_s": float(solve_time_s),
        "compile_time_s": float(compile_time_s),
        "t": (float(t_e) * np.arange(N + 1) / N).tolist(),
        "s": x[:, 0].tolist(),
        "s_dot": x[:, 2].tolist(),
        "s_ddot": x[:, 4].tolist(),
        "f_p": x[:, 1].tolist(),
        "fp_dot": x[:, 3].tolist(),
        "fp_ddot": x[:, 5].tolist(),
        "q_left": q_left.tolist(),
        "q_right": q_right.tolist(),
        "u": u.tolist(),
    }
    if extra:
        rec.update(extra)
    return rec, ver


def run_jax(scn, opts: OCPOptions, cfg=None):
    """Plan with the JAX solver: (JSON record, fine-grid Verification)."""
    from jaxgrasp.planner import SolverConfig, timed_solve

    cfg = SolverConfig() if cfg is None else cfg
    sol, t_compile, t_solve = timed_solve(scn, opts, cfg)
    res = sol.residuals
    extra = {
        "solver_options": {"ocp": dataclasses.asdict(opts), "solver": dataclasses.asdict(cfg)},
        "phase": "pbm" if bool(sol.pbm) else "phr",
        "outer_iterations": int(sol.outer_iterations),
        "inner_iterations": int(sol.inner_iterations),
        "residuals": {"primal": float(res.primal), "dual": float(res.dual), "compl": float(res.compl)},
    }
    return plan_record(scn, opts, solver="jax", status=sol.status_enum.label, message=sol.message,
                       t_e=sol.t_e, x=sol.x, u=sol.u, objective=sol.objective,
                       iterations=int(sol.inner_iterations), solve_time_s=t_solve,
                       compile_time_s=t_compile, extra=extra)


def run_casadi(scn, opts: OCPOptions):
    """Plan with CasADi + IPOPT (needs ``[reference]``): (JSON record, fine-grid Verification)."""
    from jaxgrasp import casadi_ref

    cs = casadi_ref.solve_casadi(scn, variant=opts.variant, formulation=opts.formulation, N=opts.N,
                                 substeps=opts.constraint_points)
    extra = {"solver_options": {"ocp": dataclasses.asdict(opts), "solver": casadi_ref.ipopt_options()}}
    return plan_record(scn, opts, solver="casadi", status=cs.status, message=cs.message, t_e=cs.t_e,
                       x=cs.x, u=cs.u, objective=cs.objective, iterations=cs.iterations,
                       solve_time_s=cs.solve_time_s, compile_time_s=cs.build_time_s, extra=extra)


__all__ = ["plan_record", "run_jax", "run_casadi"]

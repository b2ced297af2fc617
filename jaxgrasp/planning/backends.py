"""One plan on either back end as the same :class:`jaxgrasp.ocp.plan.Plan`, checked on the
fine grid: the JAX solver (:func:`plan_jax`) or CasADi + IPOPT (:func:`plan_casadi`, the
``[reference]`` extra). Above both back ends, so neither imports the other."""

from __future__ import annotations

from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp.plan import Plan
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning.planner import timed_solve


def plan_jax(scn, opts: OCPOptions, cfg=None, certify: bool = False):
    """Plan with the JAX solver: (checked :class:`Plan`, fine-grid Verification with its
    certificate). ``certify``: tighten an uncertified plan until its certificate holds
    (:func:`jaxgrasp.planning.certified.tighten`; its record under the certificate's
    ``tightening``, the re-solves' time in ``solve_time_s``, their program's compile or load in
    ``compile_time_s``)."""
    from jaxgrasp.model import arms
    from jaxgrasp.ocp import verify

    cfg = SolverConfig() if cfg is None else cfg
    scn = arms.ensure_ik(scn)
    # the fine-grid check's program loads on a thread beside the solver program's load
    sol, t_compile, t_solve = timed_solve(scn, opts, cfg, alongside=lambda: verify.warm_up_one(scn, opts))
    if not certify:
        return sol.to_plan(cfg, solve_time_s=t_solve, compile_time_s=t_compile).checked(scn)
    from jaxgrasp.ocp.plan import joint_angles
    from jaxgrasp.planning.certified import tighten

    sol, tight = tighten(sol, cfg)
    ver = sol.verification
    plan = sol.to_plan(cfg, solve_time_s=t_solve + tight.solve_time_s, compile_time_s=t_compile + tight.compile_time_s)
    plan = plan.with_verification(ver, joints=joint_angles(scn, opts, plan.x))
    plan.details["certificate"]["tightening"] = tight.to_json()
    return plan, ver


def plan_casadi(scn, opts: OCPOptions):
    """Plan with CasADi + IPOPT (needs ``[reference]``): (checked :class:`Plan`, fine-grid Verification)."""
    return solve_casadi_plan(scn, opts).checked(scn)


def solve_casadi_plan(scn, opts: OCPOptions) -> Plan:
    """IPOPT's :class:`Plan` before the fine-grid check (a process that plans with JAX too
    checks it where the check's programs are loaded already)."""
    from jaxgrasp import reference   # the [reference] extra, on first use

    cs = reference.solve_casadi(scn, variant=opts.variant, formulation=opts.formulation, N=opts.N,
                                substeps=opts.constraint_points)
    return cs.to_plan(scn, opts, verify=False)


def run_jax(scn, opts: OCPOptions, cfg=None):
    """(plan JSON, Verification) of :func:`plan_jax`, for scripts that read the JSON keys."""
    plan, ver = plan_jax(scn, opts, cfg)
    return plan.to_json(), ver


def run_casadi(scn, opts: OCPOptions):
    """(plan JSON, Verification) of :func:`plan_casadi`, for scripts that read the JSON keys."""
    plan, ver = plan_casadi(scn, opts)
    return plan.to_json(), ver

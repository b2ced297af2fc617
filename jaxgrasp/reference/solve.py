"""Solve the reference's NLP with IPOPT: the static certificate first, then IPOPT within the
limits, the best iterate of a stopped solve, and the result.

Before any NLP, :func:`solve_casadi` runs the static certificate of
:mod:`jaxgrasp.model.certificate` (evaluated with the JAX model; ``tests/test_certificate.py``
checks it against this package's rows): a box that cannot be held at rest at an end of the
path within fp_max is ``infeasible`` at once, with the reason. IPOPT runs within the
iteration and time limits of :class:`jaxgrasp.ocp.limits.SolveLimits`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from jaxgrasp.model.certificate import StaticCertificate, static_certificate
from jaxgrasp.ocp.limits import DEFAULT_LIMITS, IPOPT_STATUS, SolveLimits
from jaxgrasp.reference import build as _build
from jaxgrasp.reference.bounds import bounds, violation
from jaxgrasp.reference.build import IPOPT_TOL, CasadiOCP
from jaxgrasp.reference.guess import initial_guess, unpack_solution
from jaxgrasp.reference.layout import check_args
from jaxgrasp.reference.params import frozen_key, scenario_params

LIMIT_STATUSES = ("max_iterations", "time_limit")
"""Statuses of a solve stopped by a limit: it returns its best iterate."""


@dataclasses.dataclass(frozen=True)
class CasadiSolution:
    """Result of one IPOPT solve of the OCP (the back end's own result, multipliers included;
    :meth:`to_plan` gives the back-end-agnostic :class:`jaxgrasp.ocp.plan.Plan`)."""

    status: str
    """"converged" | "infeasible" | "max_iterations" | "time_limit" | "failed"."""
    message: str
    """IPOPT's return status text (with the certificate's reason, or the limit and the
    violation of the returned point, when those decided the status)."""
    variant: str
    """'const' or 'vary'."""
    formulation: str
    """'reduced' or 'full'."""
    N: int
    """Intervals."""
    substeps: int
    """RK4 steps (constraint points) per interval."""
    t_e: float
    """s, final time."""
    objective: float
    """value of the cost integral (29a)."""
    x: np.ndarray
    """(N+1, 6 or 18) node states in the paper's order [s, f_p, s_dot, f_p_dot, s_ddot,
    f_p_ddot, q_l, q_r]."""
    u: np.ndarray
    """(N, 2) controls [s''', f_p'''] (f_p''' = 0 for const)."""
    lam_g: np.ndarray
    """(n_g,) IPOPT's constraint multipliers (for warm starts)."""
    lam_x: np.ndarray
    """(n_w,) IPOPT's bound multipliers (for warm starts)."""
    iterations: int
    """IPOPT iterations."""
    solve_time_s: float
    """s, IPOPT's solve."""
    build_time_s: float
    """s, the build (and the creation of an IPOPT instance for new options)."""
    max_violation: float = float("nan")
    """largest bound or constraint violation at the returned point (IPOPT's scaling aside)."""
    w: np.ndarray | None = None
    """raw decision vector (for warm starts of the same built problem)."""
    certificate: StaticCertificate | None = None
    """the static certificate when it, not IPOPT, decided the status (no NLP was solved:
    t_e, objective, x and u are NaN)."""

    def to_plan(self, scn, opts=None, *, verify: bool = True):
        """This solve as a :class:`jaxgrasp.ocp.plan.Plan` of ``scn`` (``opts``: the
        OCPOptions; default: this solve's variant, formulation, N and substeps)."""
        from jaxgrasp.ocp.plan import Plan
        from jaxgrasp.ocp.problem import OCPOptions
        from jaxgrasp.reference.build import ipopt_options

        opts = opts or OCPOptions(variant=self.variant, formulation=self.formulation, N=self.N,
                                  constraint_points=self.substeps)
        if self.certificate is not None:
            return Plan.certified(scn, opts, "casadi", self.certificate)
        plan = Plan(t_e=float(self.t_e), x=np.asarray(self.x), u=np.asarray(self.u),
                    objective=float(self.objective), scenario=scn.name, source=scn.source, solver="casadi",
                    options=opts, status=self.status, message=self.message, iterations=int(self.iterations),
                    solve_time_s=float(self.solve_time_s), compile_time_s=float(self.build_time_s),
                    solver_options={"ocp": dataclasses.asdict(opts), "solver": ipopt_options()})
        return plan.checked(scn)[0] if verify else plan


def _certified(cert: StaticCertificate, variant: str, formulation: str, N: int, substeps: int) -> CasadiSolution:
    """The result of a certified-infeasible problem: no NLP, NaN plan."""
    nx = 18 if formulation == "full" else 6
    nan = float("nan")
    return CasadiSolution(
        status="infeasible", message=cert.reason, variant=variant, formulation=formulation,
        N=int(N), substeps=int(substeps), t_e=nan, objective=nan,
        x=np.full((int(N) + 1, nx), nan), u=np.full((int(N), 2), nan),
        lam_g=np.zeros(0), lam_x=np.zeros(0), iterations=0, solve_time_s=0.0,
        build_time_s=0.0, max_violation=nan, w=None, certificate=cert,
    )


def _check_built(built: CasadiOCP, scn, variant: str, formulation: str, N: int, substeps: int) -> None:
    """ValueError when ``built`` is for other options or other frozen scenario data."""
    want = (variant, formulation, int(N), int(substeps))
    have = (built.variant, built.formulation, built.N, built.substeps)
    if want != have:
        raise ValueError(f"built is for (variant, formulation, N, substeps) = {have}, "
                         f"asked for {want}")
    if built.key[-1] != frozen_key(scn):
        raise ValueError(f"{scn.source}: built for another path, base placement or IK "
                         "seeds; build a new one with build_casadi_ocp")


def solve_casadi(scn, variant: str = "const", formulation: str = "reduced", N: int = 100,
                 substeps: int = 1, *, built: CasadiOCP | None = None, print_level: int = 0,
                 limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL, eps: float = 1e-3,
                 warm_start: CasadiSolution | None = None) -> CasadiSolution:
    """Solve the OCP with IPOPT (MUMPS) for the scenario's current numbers.

    First the static certificate (:mod:`jaxgrasp.model.certificate`): a scenario whose box cannot
    be held at rest at an end of the path within fp_max returns ``infeasible`` at once, with
    the reason as its message, and no NLP is built or solved. IPOPT then runs within
    ``limits`` (:class:`jaxgrasp.ocp.limits.SolveLimits`); a solve that stops at a limit returns
    ``max_iterations`` / ``time_limit`` with its best iterate and that point's violation.

    ``built``: a :class:`CasadiOCP` from :func:`build_casadi_ocp` to reuse (it must have been
    built for the same variant, formulation, N, substeps and frozen scenario data: path,
    bases, seeds); without it one is built here. ``warm_start``: start from a previous
    solution of the same built problem instead of the deterministic initial guess.
    """
    check_args(variant, formulation, N, substeps)
    cert = static_certificate(scn, built.eps if built is not None else eps)
    if cert.infeasible:
        return _certified(cert, variant, formulation, N, substeps)
    if built is None:
        built = _build.build_casadi_ocp(scn, variant, formulation, N, substeps, eps)
    else:
        _check_built(built, scn, variant, formulation, N, substeps)
    extra_build = 0.0
    n_before = len(built.solvers)
    warm = warm_start is not None
    solver, t_create = built.solver(print_level, limits, tol, warm=warm)
    best = built.callbacks[(int(print_level), limits, float(tol), bool(warm))]
    if len(built.solvers) > n_before:
        extra_build = t_create
    pnum = scenario_params(scn)
    q0 = None
    if formulation == "full":
        q0 = np.asarray(built.model.qpath(0.0, pnum)[0]).ravel()
    lbw, ubw, lbg, ubg = bounds(built.layout, scn, q0)
    if warm_start is not None:
        w0 = pack_from_solution(built, warm_start)
        kw = dict(lam_g0=warm_start.lam_g, lam_x0=warm_start.lam_x)
    else:
        w0 = initial_guess(built, scn, pnum)
        kw = {}
    best.reset(lbw, ubw, lbg, ubg)
    t0 = time.perf_counter()
    res = solver(x0=w0, p=pnum, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, **kw)
    t_solve = time.perf_counter() - t0
    st = solver.stats()
    msg = str(st.get("return_status", "unknown"))
    status = IPOPT_STATUS.get(msg, "failed")
    iters = int(st.get("iter_count", -1))
    w = np.asarray(res["x"]).ravel()
    viol = violation(w, np.asarray(res["g"]).ravel(), lbw, ubw, lbg, ubg)
    obj = float(res["f"])
    if status in LIMIT_STATUSES:
        if best.best is not None and (max(best.best[1], best.feas_tol), best.best[2]) < (
                max(viol, best.feas_tol), obj):
            _, viol, obj, w = best.best
        msg = (f"{msg}: stopped by the limit ({iters} iterations, {t_solve:.1f} s; limits "
               f"{limits.max_iterations} iterations, {limits.time_limit_s:g} s); best iterate's "
               f"largest violation {viol:.3g}")
    best.bounds = None
    te, x, u = unpack_solution(built.layout, w)
    return CasadiSolution(
        status=status, message=msg, variant=variant, formulation=formulation, N=int(N),
        substeps=int(substeps), t_e=te, objective=obj, x=x, u=u,
        lam_g=np.asarray(res["lam_g"]).ravel(), lam_x=np.asarray(res["lam_x"]).ravel(),
        iterations=iters, solve_time_s=t_solve,
        build_time_s=built.build_time_s + extra_build, max_violation=viol, w=w,
    )


def pack_from_solution(ocp: CasadiOCP, sol: CasadiSolution) -> np.ndarray:
    """Decision vector of a previous solution (its raw ``w`` when it has the same layout)."""
    if sol.w is not None and sol.w.size == ocp.layout.n_w:
        return np.array(sol.w, dtype=float)
    raise ValueError("warm_start: the solution comes from a problem of another layout")

"""The optimal plan as a differentiable function of the scenario.

t_e*, the objective J*, the node trajectories and the derived figures (f_p(0), f_p,max,
f_p,med) are functions of every numeric :class:`~jaxgrasp.model.scenario.Scenario` field (mu,
safety, mass, size, com_offset, pad_radius, pad_offset, qdot_max, f_p bounds, jerk bounds,
k1, k2, the base poses, the path's control points) that work under ``jax.grad``,
``jax.jacfwd``, ``jax.jvp`` and ``jax.vmap``. The derivative is the implicit function
theorem's at the converged KKT point (:mod:`jaxgrasp.nlp.implicit`), never the while loop's:

* :func:`plan_outputs` ``(scn, opts) -> DiffPlan``: set-up, solve and derivative in one
  traceable function (vmap it over a batch of scenarios, grad it, ...);
* :func:`outputs_at` ``(scn, point, opts)``: the same at an already solved point
  (:func:`plan_point` of a :class:`~jaxgrasp.planning.planner.Solution`), so the solver program that
  produced it is not traced again;
* stored programs: on known values (and under an eager reverse pass) both functions run
  compiled programs kept per options and shapes, in the process and in the compile cache, so
  a numeric change of the scenario never retraces (:data:`TRACES` counts the traces);
* :func:`envelope_objective` : dJ*/dθ = ∂L/∂θ at (x*, λ*), one reverse pass, the check;
* :func:`degeneracy`: rows active with a zero multiplier or inactive at zero slack, named;
* :func:`sensitivity_record`: the ``"sensitivity"`` key of ``python -m jaxgrasp.solve
  --sensitivity mu,mass,com_offset.0 --json OUT``.

The scales of the scaled NLP (T0, F, J0, the variable scales) are held fixed: the physical
optimum does not depend on them, so its derivative is the same. The path enters the solver
through the feature table of the set-up program (:func:`jaxgrasp.ocp.problem.feature_table`),
which is differentiated too. The IK branch is held fixed (a discrete choice). Field names
are the sweep's: ``mu``, ``com_offset.0``, ``qdot_max`` (all six joints moved together, as
the sweep sets them), ``path.position.I.J``, ``path.euler_xyz.I.J``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.ocp import problem
from jaxgrasp.nlp import implicit
from jaxgrasp.nlp.implicit import ImplicitConfig
from jaxgrasp.nlp.stages import evaluate
from jaxgrasp.ocp.problem import OCPOptions, Params, Scales
from jaxgrasp.model.scenario import NUMERIC_FIELDS, Scenario
from jaxgrasp.nlp import Multipliers, SolverConfig, Status, solve_nlp
from jaxgrasp.ocp.verify import fp_mean, sample_trajectory
from jaxgrasp.planning import compiled
from jaxgrasp.runtime import programs

try:  # the primal of a tracer whose value is known (eager jax.grad / jax.jvp)
    from jax._src.core import to_concrete_value as _to_concrete
except ImportError:  # pragma: no cover (an older or newer JAX: every tracer counts as abstract)
    def _to_concrete(x):
        return None

FINE_GRID = 4001
"""Instants of the fine grid f_p,max is taken over (the verification's)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DiffPlan:
    """The figures of an optimal plan, each differentiable in the scenario's numeric fields."""

    t_e: jax.Array
    """s, final time t_e*."""
    objective: jax.Array
    """J* = integral of 1 + k1 f_p + k2 u'u (SI)."""
    x: Float[Array, "*b nodes nx"]
    """Node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q)] (SI)."""
    u: Float[Array, "*b nodes-1 2"]
    """Jerks on each interval (1/s^3, N/s^3)."""
    f_p0: jax.Array
    """N, f_p(0)."""
    f_p_max: jax.Array
    """N, max of f_p(t) over the fine grid."""
    f_p_mean: jax.Array
    """N, time average of f_p."""
    status: jax.Array
    """int :class:`~jaxgrasp.nlp.Status` of the solve (derivatives are NaN unless CONVERGED)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlanPoint:
    """A solved point in the solver's own (scaled) variables: what the derivative is taken at."""

    w: Float[Array, "*b nodes n"]
    """Scaled stage vectors."""
    p: Float[Array, "*b 1"]
    """log(t_e / T0)."""
    mult: Multipliers
    """Multipliers of the scaled NLP."""
    status: jax.Array
    """int Status code."""
    scales: Scales
    """The scales the point was solved with (held fixed)."""


def plan_point(sol) -> PlanPoint:
    """The solver's point of a :class:`~jaxgrasp.planning.planner.Solution` (unbatched or batched)."""
    sc = sol.params.scales
    x_tau, v = problem.to_tau(sol.x, sol.u, sol.t_e)
    v = jnp.concatenate([v, jnp.zeros_like(v[..., :1, :])], -2)
    w = jnp.concatenate([x_tau, v], -1) / sc.w[..., None, :]
    p = jnp.log(sol.t_e / sc.T0)[..., None]
    return PlanPoint(w=w, p=p, mult=sol.multipliers, status=sol.status, scales=sc)


def solver_params(scn: Scenario, opts: OCPOptions, scales: Scales) -> Params:
    """The stage functions' parameters as functions of ``scn`` (the feature table included, the
    scales held fixed): the solver program's :class:`~jaxgrasp.ocp.problem.Params`."""
    table = problem.feature_table(scn, opts)
    features, pieces = (None, None) if table is None else table
    prm = Params(scn=scn, scales=jax.lax.stop_gradient(scales), features=features, pieces=pieces)
    return problem.solver_params(prm, opts)


def _fixed_and_data(opts: OCPOptions):
    return jnp.asarray(problem.fixed_mask(opts)), jnp.arange(opts.N + 1)


def _figures(nlp, w, p, prm: Params, opts: OCPOptions, status) -> DiffPlan:
    """Physical figures from the scaled point (w, p)."""
    sc = prm.scales
    n_x = opts.n_x
    W = w * sc.w
    t_e = sc.T0 * jnp.exp(p[0])
    x, u = problem.to_physical(W[:, :n_x], W[:-1, n_x:], t_e)
    _, data = _fixed_and_data(opts)
    J = evaluate(nlp, w, p, data, prm)[0] * sc.J0
    t = jnp.linspace(0.0, 1.0, FINE_GRID) * t_e
    fp_fine = sample_trajectory(t_e, x, u, t)[:, 1]
    return DiffPlan(t_e=t_e, objective=J, x=x, u=u, f_p0=x[0, 1], f_p_max=jnp.max(fp_fine),
                    f_p_mean=fp_mean(t_e, x, u), status=status)


def _at(scn: Scenario, point: PlanPoint, opts: OCPOptions, icfg: ImplicitConfig):
    """(nlp, parameters, active set, differentiable (w, p)) at ``point``."""
    check_options(opts)
    nlp = problem.build_nlp(opts)
    fixed, data = _fixed_and_data(opts)
    prm = solver_params(scn, opts, point.scales)
    sg = jax.lax.stop_gradient
    active = implicit.active_set(nlp, sg(point.w), sg(point.p), sg(point.mult), data, sg(prm), icfg.degenerate_tol)
    w, p = implicit.implicit_point(nlp, point.w, point.p, point.mult, point.status, fixed, data, prm, active, icfg)
    return nlp, prm, active, w, p


def outputs_at(scn: Scenario, point: PlanPoint, opts: OCPOptions, icfg: ImplicitConfig = ImplicitConfig()
               ) -> DiffPlan:
    """The plan's figures at a solved ``point`` as differentiable functions of ``scn`` (whose
    values must be those the point was solved for; :func:`plan_point` gives the point).

    One compiled program per options and argument shapes (:func:`outputs_program`): called on
    concrete values it runs the stored program; under ``jax.grad`` / ``jvp`` / ``vmap`` / ``jit``
    it is that program's jitted function, so the transformation's own programs are kept too."""
    check_options(opts)
    scn = _plain(scn)
    if not _any_tracer((scn, point, icfg)):
        return _outputs_stored(opts, scn, point, icfg)
    if _reverse_only(scn) and not _any_tracer((point, icfg)):
        return _outputs_reverse(opts, scn, point, icfg)
    return outputs_program(opts)(scn, point, icfg)


def solve_point(scn: Scenario, opts: OCPOptions, cfg: SolverConfig = SolverConfig(),
                warm: PlanPoint | None = None) -> PlanPoint:
    """The planner's solve as a traceable function of ``scn`` (set-up, then the solver from the
    set-up's guess or from ``warm``, a previous point whose scales are kept), gradients stopped."""
    sg = jax.lax.stop_gradient
    scn = sg(scn)
    if cfg.second_order is None:
        # the planner's choice (compiled.core_one): Gauss-Newton curvature in the constraints
        cfg = dataclasses.replace(cfg, second_order=False)
    w0, p0, prm0 = problem.initial_guess(scn, opts)
    cert = problem.static_infeasible(scn, opts.eps)
    scales, mult0 = prm0.scales, None
    if warm is not None:
        scales, w0, p0, mult0 = warm.scales, warm.w, warm.p, warm.mult
        prm0 = dataclasses.replace(prm0, scales=scales)
    nlp = problem.build_nlp(opts)
    fixed, data = _fixed_and_data(opts)
    res = solve_nlp(nlp, sg(w0), sg(p0), fixed, data, sg(problem.solver_params(prm0, opts)), cfg,
                    mult0=None if mult0 is None else sg(mult0), skip=cert)
    status = jnp.where(cert, jnp.int32(Status.INFEASIBLE), res.status)
    return PlanPoint(w=res.w, p=res.p, mult=res.mult, status=status, scales=scales)


def plan_outputs(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                 icfg: ImplicitConfig = ImplicitConfig(), warm: PlanPoint | None = None) -> DiffPlan:
    """The differentiable solve: the optimal plan's figures as functions of ``scn``.

    One traceable function (jit it with ``opts`` static; vmap it over stacked scenarios). The
    scenario's IK branches must be chosen (:func:`jaxgrasp.model.arms.resolve_ik`) first.

    Called on concrete values, or under an eager ``jax.grad`` / ``jax.jvp`` (where the solve's
    input is known: the solve is gradient-stopped), the solve runs the command lines' stored
    set-up and solver programs, and the figures :func:`outputs_at`'s programs: a numeric change
    of ``scn`` compiles nothing. Under ``jax.jit`` / ``jax.vmap`` the solve is one jitted
    function traced into the caller's program (once per shapes and statics).

    >>> dtdmu = jax.grad(lambda mu: plan_outputs(scn.replace(mu=mu), opts).t_e)(scn.mu)
    """
    check_options(opts)
    scn = _plain(scn)
    point = _solve(scn, opts, cfg, warm)
    return outputs_at(scn, point, opts, icfg)


# ---------------------------------------------------------------------------------------
# Compiled programs of the differentiable solve (a numeric change of the scenario never
# retraces: benchmarks/library_calls.py)
# ---------------------------------------------------------------------------------------

TRACES: Counter = Counter()
"""Traces of the differentiable solve's own programs by name ("solve", "point", "outputs",
"outputs_vjp"): each program's Python body adds one when it runs, which is once per trace (a
program loaded from the store of exported programs is not traced at all)."""


def _any_tracer(tree) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _plain(scn: Scenario) -> Scenario:
    """``scn`` unlabelled, its concrete leaves as strongly typed arrays (a Python float or a
    weakly typed value would select a program of its own); tracers as they are."""
    def leaf(x):
        if isinstance(x, jax.core.Tracer) or (isinstance(x, jax.Array) and not x.weak_type):
            return x
        return jnp.asarray(np.asarray(x))

    return jax.tree_util.tree_map(leaf, scn.unlabelled())


def _concrete(tree):
    """``tree`` with each tracer replaced by its value where that is known (under an eager
    ``jax.grad`` or ``jax.jvp``), or None where a leaf is abstract (under ``jax.jit``, ``jax.vmap``)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    out = []
    for x in leaves:
        if isinstance(x, jax.core.Tracer):
            v = _to_concrete(x)
            if v is None:
                return None
            x = jnp.asarray(np.asarray(v))
        out.append(x)
    return jax.tree_util.tree_unflatten(treedef, out)


PYTREE_TYPES = (PlanPoint, DiffPlan, ImplicitConfig)
"""Pytree node types of the programs' arguments and results besides the planner's."""


def _through_store(name: str, fn, static, args: tuple, opts: OCPOptions, storable: bool = True):
    """The planner's store (:func:`compiled.through_store`) with this module's pytree types too."""
    def say():
        compiled.log.info("compiling the differentiable plan's %s program for N = %d %s (first run only; later "
                          "runs load it from the cache)", name, opts.N, opts.variant)

    if not storable:
        return fn
    return programs.stored(name, fn, static, args, compiled.PYTREE_TYPES + PYTREE_TYPES, say)


@functools.lru_cache(maxsize=None)
def solve_program(opts: OCPOptions):
    """:func:`solve_point` jitted for these options ((scn, cfg, warm) -> PlanPoint)."""
    def run(scn, cfg, warm):
        TRACES["solve"] += 1
        return solve_point(scn, opts, cfg, warm)

    return jax.jit(run)


@functools.lru_cache(maxsize=None)
def outputs_program(opts: OCPOptions):
    """:func:`outputs_at`'s body jitted for these options ((scn, point, icfg) -> DiffPlan)."""
    def run(scn, point, icfg):
        TRACES["outputs"] += 1
        nlp, prm, _, w, p = _at(scn, point, opts, icfg)
        return _figures(nlp, w, p, prm, opts, point.status)

    return jax.jit(run)


FLOAT_FIGURES = ("t_e", "objective", "x", "u", "f_p0", "f_p_max", "f_p_mean")
"""The differentiable fields of :class:`DiffPlan` (all but the status)."""


@functools.lru_cache(maxsize=None)
def outputs_vjp_program(opts: OCPOptions):
    """The pullback of :func:`outputs_at` over the scenario's float leaves, jitted
    ((scn, point, icfg, cotangents of FLOAT_FIGURES) -> cotangents of those leaves)."""
    def run(scn, point, icfg, cot):
        TRACES["outputs_vjp"] += 1
        floats, merge, _ = _float_leaves(scn)

        def figs(fl):
            nlp, prm, _, w, p = _at(merge(fl), point, opts, icfg)
            out = _figures(nlp, w, p, prm, opts, point.status)
            return tuple(getattr(out, k) for k in FLOAT_FIGURES)

        return jax.vjp(figs, floats)[1](tuple(cot))[0]

    return jax.jit(run)


def _outputs_stored(opts: OCPOptions, scn: Scenario, point: PlanPoint, icfg: ImplicitConfig) -> DiffPlan:
    args = (scn, point, icfg)
    return _through_store("outputs_at", outputs_program(opts), (opts,), args, opts)(*args)


def _reverse_only(tree) -> bool:
    """Whether every tracer in ``tree`` is an eager reverse-mode one (``jax.grad``, ``jax.vjp``)
    over a known value: the pullback can then be a stored program of its own."""
    tracers = [x for x in jax.tree_util.tree_leaves(tree) if isinstance(x, jax.core.Tracer)]
    # one level only: under jax.hessian or grad of grad the primal is itself a tracer; and a
    # reverse pass only (the trace's is_vjp): jax.linearize's linear map is evaluated forward,
    # which a custom_vjp cannot do, so it takes the traced route
    return bool(tracers) and all(type(x).__name__ == "LinearizeTracer"
                                 and getattr(getattr(x, "_trace", None), "is_vjp", False)
                                 and not isinstance(getattr(x, "primal", None), jax.core.Tracer)
                                 for x in tracers) and _concrete(tree) is not None


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _outputs_reverse(opts, scn, point, icfg):
    """:func:`outputs_at` under an eager reverse pass: the figures and their pullback are both
    stored programs (no trace of the implicit derivative in a warm process)."""
    return _outputs_stored(opts, scn, point, icfg)


def _outputs_reverse_fwd(opts, scn, point, icfg):
    return _outputs_stored(opts, scn, point, icfg), (scn, point, icfg)


def _outputs_reverse_bwd(opts, res, cot):
    scn, point, icfg = res
    cot = tuple(getattr(cot, k) for k in FLOAT_FIGURES)
    args = (scn, point, icfg, cot)
    g = _through_store("outputs_vjp", outputs_vjp_program(opts), (opts,), args, opts)(*args)
    _, _, cot_merge = _float_leaves(scn)
    return cot_merge(list(g)), None, None


_outputs_reverse.defvjp(_outputs_reverse_fwd, _outputs_reverse_bwd)


def _point_of(sol) -> PlanPoint:
    TRACES["point"] += 1
    return plan_point(sol)


_point_program = jax.jit(_point_of)


def _solve(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, warm: PlanPoint | None) -> PlanPoint:
    """The solve of :func:`plan_outputs`: where its inputs are known, the stored programs (the
    planner's set-up and solver programs from the set-up's guess, :func:`solve_program` from
    ``warm``); else :func:`solve_program` inside the caller's trace."""
    known = _concrete((scn, cfg, warm))
    if known is None:
        return solve_program(opts)(scn, cfg, warm)
    scn, cfg, warm = known
    if warm is None:
        args = compiled.core_args(scn, opts, cfg, False)
        sol = compiled.solver_program(opts, cfg, False, args)(*args)
        return _point_program(sol)
    args = (scn, cfg, warm)
    return _through_store("solve_point", solve_program(opts), (opts, compiled.cfg_key(cfg)), args, opts,
                          not cfg.verbose)(*args)


def envelope_objective(scn: Scenario, point: PlanPoint, opts: OCPOptions,
                       icfg: ImplicitConfig = ImplicitConfig()) -> dict[str, jax.Array]:
    """dJ*/dθ by the envelope theorem: J0 ∂L/∂θ at the point's (x*, λ*) (the multipliers of the
    active set), as a dict of gradients of the numeric fields. Independent of the KKT solve."""
    nlp = problem.build_nlp(opts)
    fixed, data = _fixed_and_data(opts)
    sg = jax.lax.stop_gradient
    prm0 = sg(solver_params(scn, opts, point.scales))
    active = implicit.active_set(nlp, point.w, point.p, point.mult, data, prm0, icfg.degenerate_tol)
    mult = implicit.active_multipliers(point.mult, active)

    def L(num):
        prm = solver_params(with_numeric(scn, num), opts, point.scales)
        return implicit.lagrangian(nlp, point.w, point.p, mult, data, prm) * point.scales.J0

    return jax.grad(L)(numeric(scn))


def numeric(scn: Scenario) -> dict[str, jax.Array]:
    """The scenario's numeric (differentiable) fields by name."""
    return {f: getattr(scn, f) for f in NUMERIC_FIELDS}


def with_numeric(scn: Scenario, num: dict[str, jax.Array]) -> Scenario:
    """``scn`` with its numeric fields replaced."""
    return dataclasses.replace(scn, **num)


# ---------------------------------------------------------------------------------------
# Field names (the sweep's) and the gradient of the command line
# ---------------------------------------------------------------------------------------


def check_options(opts: OCPOptions) -> None:
    """ValueError for options the differentiable solve does not cover: the full formulation fixes
    q(0) at the IK's value, a function of the kinematic fields outside the stage functions."""
    if opts.formulation != "reduced":
        raise ValueError(f"formulation = {opts.formulation!r}: sensitivities need the reduced formulation "
                         "(the full one's fixed q(0) from the IK is not differentiated)")


def _float_leaves(tree):
    """(the inexact leaves of ``tree``, leaves -> tree, leaves -> cotangent tree with float0
    zeros for the integer leaves): differentiation over the floats alone."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    is_f = [jnp.issubdtype(jnp.result_type(x), jnp.inexact) for x in leaves]
    floats = [x for x, f in zip(leaves, is_f) if f]

    def fill(fl, other):
        it = iter(fl)
        return jax.tree_util.tree_unflatten(treedef, [next(it) if f else other(x) for x, f in zip(leaves, is_f)])

    def merge(fl):
        return fill(fl, lambda x: x)

    def cot_merge(fl):
        return fill(fl, lambda x: np.zeros(np.shape(x), jax.dtypes.float0))

    return floats, merge, cot_merge


__all__ = ["DiffPlan", "ImplicitConfig", "PlanPoint", "envelope_objective", "check_options", "numeric", "outputs_at", "plan_outputs", "plan_point", "outputs_program", "solve_point", "solve_program", "solver_params", "TRACES", "with_numeric"]

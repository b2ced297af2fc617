"""Plan a grasped motion: build the OCP of :mod:`jaxgrasp.problem` and solve it.

``solve_ocp(scn, OCPOptions(...))`` returns a :class:`Solution` (trajectory, t_e,
multipliers, KKT residuals, status). ``solve_ocp_batch`` (:mod:`jaxgrasp.batch`, re-exported
here) solves a stacked batch of scenarios (any numeric field may differ: mu, mass,
com_offset, fp_max, path control points of one shape, ...) through a single compilation of
the vmapped solver.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp import arms, problem, programs
from jaxgrasp.problem import OCPOptions, Params, Scales
from jaxgrasp.robust import RobustSet
from jaxgrasp.scenario import Scenario
from jaxgrasp.nlp.compact import solve_nlp_compacted
from jaxgrasp.solver import Multipliers, Residuals, SolverConfig, Status, solve_nlp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Solution:
    """An optimal plan (or the solver's last iterate) with everything needed to check it.

    Arrays may carry a leading batch axis (from :func:`solve_ocp_batch`).
    """

    t_e: jax.Array
    """s, final time."""
    objective: jax.Array
    """cost integral of 1 + k1 f_p + k2 u'u (SI)."""
    x: Float[Array, "*b nodes nx"]
    """node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q_l, q_r)]."""
    u: Float[Array, "*b nodes-1 2"]
    """piecewise-constant jerks [s, f_p] on each interval (time derivatives, 1/s^3, N/s^3)."""
    multipliers: Multipliers
    """multipliers of the scaled NLP (see problem.unscale_multipliers for SI)."""
    residuals: Residuals
    """KKT residuals (primal, dual, complementarity) of the scaled NLP."""
    status: jax.Array
    """int code of :class:`jaxgrasp.solver.Status`."""
    outer_iterations: jax.Array
    inner_iterations: jax.Array
    rho: jax.Array
    """final penalty."""
    pbm: jax.Array
    """True when the plan came from the penalty/barrier (PBM) phase, False from PHR (the
    fallback, or the only phase with ``SolverConfig(pbm_first=0)``)."""
    params: Params
    """scenario and scales the plan was computed for."""
    static_infeasible: jax.Array
    """True when holding the box at rest at an end of the path needs more than fp_max."""
    options: OCPOptions = dataclasses.field(metadata=dict(static=True))

    @property
    def scenario(self) -> Scenario:
        return self.params.scn

    @property
    def t(self) -> jax.Array:
        """Node times."""
        N = self.options.N
        return self.t_e[..., None] * jnp.arange(N + 1) / N

    @property
    def status_enum(self) -> Status:
        return Status(int(self.status))

    @property
    def message(self) -> str:
        st = self.status_enum
        if st == Status.INFEASIBLE and bool(self.static_infeasible):
            return ("infeasible: holding the box at rest at an end of the path needs more than "
                    "fp_max (static friction requirement m g / (2 mu*) exceeds the bound)")
        return st.message

    @property
    def converged(self) -> bool:
        return self.status_enum == Status.CONVERGED

    def multipliers_si(self) -> Multipliers:
        return problem.unscale_multipliers(self.multipliers, self.params, self.options)

    @functools.cached_property
    def verification(self):
        """The fine-grid re-check of this (unbatched) plan: :class:`jaxgrasp.verify.Verification`,
        computed on first access from the plan alone (4001 instants)."""
        from jaxgrasp.verify import verify

        if jnp.ndim(self.t_e) != 0:
            raise ValueError("verification: a batched Solution; verify one plan at a time "
                             "(jax.tree_util.tree_map(lambda a: a[i], sol)) or use verify.verify_batch")
        return verify(self)

    @property
    def verified(self) -> bool:
        """Converged and within the fine-grid tolerances of :meth:`Verification.within`."""
        return self.converged and self.verification.within()

    def to_plan(self, cfg: SolverConfig | None = None, *, solve_time_s: float = 0.0, compile_time_s: float = 0.0):
        """This (unbatched) solution as the back-end-agnostic :class:`jaxgrasp.plan_record.Plan`
        (``cfg``: the SolverConfig it was solved with, recorded in the plan)."""
        from jaxgrasp.plan_record import Plan

        return Plan.from_solution(self, cfg, solve_time_s=solve_time_s, compile_time_s=compile_time_s)


def _setup_one(scn: Scenario, opts: OCPOptions):
    """The part of a solve that depends on the path's shape: initial guess, scales, feature
    table (the IK and path geometry, tabulated once) and the static certificate."""
    w0, p0, prm = problem.initial_guess(scn, opts)
    return w0, p0, prm, problem.static_infeasible(scn, opts.eps)


def _solver_inputs(opts: OCPOptions, cfg: SolverConfig):
    """(cfg, nlp, fixed mask, node data) of the solver program for these options."""
    if cfg.second_order is None:
        # Gauss-Newton curvature in the constraints (see SolverConfig.second_order): fewer
        # Newton steps than the exact curvature on the reduced form, and the only one that
        # compiles in reasonable time on the full form (RK4 of J^-1 xi)
        cfg = dataclasses.replace(cfg, second_order=False)
    if cfg.reg_update is None:
        cfg = dataclasses.replace(cfg, reg_update="nielsen" if opts.formulation == "full" else "classic")
    return cfg, problem.build_nlp(opts), jnp.asarray(problem.fixed_mask(opts)), jnp.arange(opts.N + 1)


def _solution(res, prm: Params, certificate, opts: OCPOptions) -> Solution:
    """The plan in SI units from the scaled NLP's result."""
    sc = prm.scales
    w = res.w * sc.w
    n_x = opts.n_x
    t_e = sc.T0 * jnp.exp(res.p[0])
    x, u = problem.to_physical(w[:, :n_x], w[:-1, n_x:], t_e)
    status = jnp.where(certificate, jnp.int32(Status.INFEASIBLE), res.status)
    return Solution(
        t_e=t_e, objective=res.objective * sc.J0, x=x, u=u,
        multipliers=res.mult, residuals=res.residuals, status=status,
        outer_iterations=res.outer_iterations, inner_iterations=res.inner_iterations,
        rho=res.rho, pbm=res.pbm, params=dataclasses.replace(prm, features=None, pieces=None),
        static_infeasible=certificate, options=opts,
    )


def _core_one(w0, p0, prm: Params, certificate, opts: OCPOptions, cfg: SolverConfig) -> Solution:
    """The iterations, from the set-up's output (for the reduced form with a feature table,
    independent of the path's shape: :func:`problem.solver_params`)."""
    cfg, nlp, fixed, data = _solver_inputs(opts, cfg)
    # holding the box at rest at an end already needs more than fp_max: no iterations
    res = solve_nlp(nlp, w0, p0, fixed, data, prm, cfg, skip=certificate)
    return _solution(res, prm, certificate, opts)


def _core_queue(w0, p0, prm: Params, certificate, opts: OCPOptions, cfg: SolverConfig, slots: int) -> Solution:
    """A batch of set-up outputs solved ``slots`` at a time, finished problems making way for
    waiting ones (:func:`jaxgrasp.nlp.compact.solve_nlp_compacted`): same plans as the vmapped
    :func:`_core_one`, without the batch waiting on its slowest problem."""
    cfg, nlp, fixed, data = _solver_inputs(opts, cfg)
    res, _ = solve_nlp_compacted(nlp, w0, p0, fixed, data, prm, cfg, certificate, slots=slots)
    return jax.vmap(lambda r, q, c: _solution(r, q, c, opts))(res, prm, certificate)


def _setup_options(opts: OCPOptions) -> OCPOptions:
    """The options the set-up depends on (not the variant nor the constraint points), so
    const and vary plans on one path share a set-up program."""
    return dataclasses.replace(opts, variant="const", constraint_points=1, robust=0)


@functools.lru_cache(maxsize=None)
def _setup_fn(opts: OCPOptions, batched: bool):
    def run(scn):
        return _setup_one(scn, opts)

    return jax.jit(jax.vmap(run) if batched else run)


@functools.lru_cache(maxsize=None)
def _core_fn(opts: OCPOptions, cfg_static: tuple, batched: bool, slots: int | None = None):
    return jax.jit(_core_body(opts, batched, slots))


def _core_body(opts: OCPOptions, batched: bool, slots: int | None):
    """The solver program's function: one problem, a vmapped batch, or (``slots``) a queue."""
    def run(w0, p0, prm, certificate, cfg):
        return _core_one(w0, p0, prm, certificate, opts, cfg)

    if batched and slots:
        return lambda w0, p0, prm, certificate, cfg: _core_queue(w0, p0, prm, certificate, opts, cfg, slots)
    return jax.vmap(run, in_axes=(0, 0, 0, 0, None)) if batched else run


def _cfg_key(cfg: SolverConfig) -> tuple:
    """The config's static fields (those that select a compiled program)."""
    return tuple(getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.metadata.get("static"))


log = logging.getLogger("jaxgrasp")

# cold trace + XLA compile of one program on a 2-core CPU (benchmarks/results/end_to_end.md;
# the full form: solver_vs_casadi_full.md, 32-36 s)
_COMPILE_ESTIMATE_S = {"setup": 30.0, "reduced": 30.0, "full": 60.0}


def _announce_core(opts: OCPOptions, batched: bool):
    def say():
        est = _COMPILE_ESTIMATE_S[opts.formulation]
        log.info("compiling the N = %d %s %s solver program%s (first run only, ~%.0f s or more on a "
                 "2-core CPU; later runs load it from the cache)", opts.N, opts.formulation, opts.variant,
                 " (batched)" if batched else "", est)
    return say


def _announce_setup(opts: OCPOptions, scn: Scenario, batched: bool):
    def say():
        log.info("compiling the problem set-up for paths of %d control points%s (first run only, "
                 "~%.0f s or more on a 2-core CPU)", scn.n_ctrl, " (batched)" if batched else "",
                 _COMPILE_ESTIMATE_S["setup"])
    return say


def _through_store(name: str, fn, static, args: tuple, announce, storable: bool = True):
    """``fn`` from the store of exported programs when the compile cache is on
    (:mod:`jaxgrasp.programs`), else ``fn`` itself (a plain jit). ``storable`` False: ``fn``
    itself always (a program with host callbacks, e.g. the solver's verbose printing, cannot
    be exported)."""
    if not storable or programs.enable_persistent_cache() is None:
        return fn
    programs.register_pytree_types(*_PYTREE_TYPES)
    call, _ = programs.exported(name, fn, static, args, announce=announce)
    return call


def _setup_program(opts: OCPOptions, batched: bool, scn: Scenario):
    so = _setup_options(opts)
    return _through_store("setup_batch" if batched else "setup", _setup_fn(so, batched), (so,), (scn,),
                          _announce_setup(opts, scn, batched))


def _program(opts: OCPOptions, cfg: SolverConfig, batched: bool, args: tuple, slots: int | None = None):
    """The solver program for these options and argument shapes (``args`` = the set-up's
    output with :func:`problem.solver_params`, then ``cfg``); ``slots``: a queue program."""
    if batched and slots:
        return _through_store("solve_ocp_queue", _core_fn(opts, _cfg_key(cfg), True, slots),
                              (opts, _cfg_key(cfg), slots), args, _announce_core(opts, True), not cfg.verbose)
    return _through_store("solve_ocp_batch" if batched else "solve_ocp", _core_fn(opts, _cfg_key(cfg), batched),
                          (opts, _cfg_key(cfg)), args, _announce_core(opts, batched), not cfg.verbose)


def _guess(scn: Scenario, opts: OCPOptions, guess) -> Any:
    """``guess`` as a :class:`jaxgrasp.warm_start.InitialGuess`, or None for the set-up's
    septic guess ("septic"; also "bound" where the bound finds no motion)."""
    if guess is None or (isinstance(guess, str) and guess == "septic"):
        return None
    if isinstance(guess, str):
        if guess != "bound":
            raise ValueError(f"guess = {guess!r}: expected 'septic', 'bound' or an InitialGuess")
        from jaxgrasp import warm_start

        return warm_start.bound_guess(scn, opts)
    return guess


def _with_robust(prm: Params, opts: OCPOptions, robust: RobustSet | None) -> Params:
    """The parameters with the realisations of a robust problem (``opts.robust`` of them)."""
    count = 0 if robust is None else robust.count
    if count != opts.robust:
        raise ValueError(f"robust: {count} realisations given for OCPOptions(robust={opts.robust})")
    return prm if robust is None else dataclasses.replace(prm, robust=robust)


def _core_args(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, batched: bool, guess=None,
               robust: RobustSet | None = None) -> tuple:
    """Run the set-up program; the solver program's arguments (with ``guess``, an
    InitialGuess of one problem, in place of the septic w0, p0 and in the same scaling;
    ``robust``: the realisations of a robust problem, batched like ``scn``)."""
    w0, p0, prm, certificate = _setup_program(opts, batched, scn)(scn)
    prm = _with_robust(prm, opts, robust)
    if guess is not None:
        if batched:
            raise ValueError("guess: one InitialGuess serves an unbatched solve only")
        w0, p0 = problem.scaled_guess(scn, opts, prm.scales, guess.t_e, guess.x, guess.u)
    return (w0, p0, problem.solver_params(prm, opts), certificate, cfg)


def _with_scenario(sol: Solution, scn: Scenario) -> Solution:
    """The plan with the caller's scenario (labels and path) in its parameters."""
    return dataclasses.replace(sol, params=dataclasses.replace(sol.params, scn=scn))


def solve_ocp(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
              guess="septic", robust: RobustSet | None = None) -> Solution:
    """Solve one OCP: a set-up program per path shape, a solver program per options (the
    reduced form's serves paths of every shape); compiled once, across processes with the
    cache on. An unresolved scenario gets its IK branches first (:func:`arms.ensure_ik`).

    ``guess``: "septic" (the set-up's, :func:`problem.initial_guess`), "bound" (from the
    convex bound's profile, :mod:`jaxgrasp.warm_start`: a host SOCP first) or an
    :class:`jaxgrasp.warm_start.InitialGuess`; the guess changes no program. ``robust``: the
    realisations of a robust problem (``opts.robust`` of them, :mod:`jaxgrasp.robust_plan`)."""
    scn = arms.ensure_ik(scn)
    plain = scn.unlabelled()
    ahead = _compile_ahead(plain, opts, cfg, robust)
    args = _core_args(plain, opts, cfg, False, _guess(scn, opts, guess), robust)
    exe = ahead.result() if ahead is not None else None
    if exe is not None:
        try:
            return _with_scenario(exe(*args), scn)
        except TypeError:   # arguments typed unlike the ones it was compiled for (e.g. an int option)
            pass
    return _with_scenario(_program(opts, cfg, False, args)(*args), scn)


_AHEAD: dict[Any, Any] = programs.holds({})
_AHEAD_LOCK = threading.Lock()


def _compile_ahead(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, robust: RobustSet | None = None):
    """The solver program compiled from the set-up's output shapes on a thread of its own,
    beside the set-up program's compilation: a first plan waits for the longer of the two,
    not for their sum (the sweep's cold run, benchmarks/end_to_end.py). Returns a Future of
    the compiled executable, or None where the set-up program is already stored (a warm
    process: loading both one after the other is quicker than tracing the set-up's shapes)."""
    so = _setup_options(opts)
    shared = opts.formulation == "reduced" and opts.feature_pieces > 0     # one program for every shape
    key = (opts, _cfg_key(cfg)) if shared else (opts, _cfg_key(cfg), scn.shape_key())
    with _AHEAD_LOCK:
        if key in _AHEAD:
            return _AHEAD[key]
        if programs.enable_persistent_cache() is not None and programs.is_stored("setup", (so,), (scn,)):
            return None
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(1)
        _AHEAD[key] = fut = pool.submit(_solver_program_ahead, scn, opts, cfg, robust)
        pool.shutdown(wait=False)
    return fut


def _solver_program_ahead(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, robust: RobustSet | None = None):
    """The compiled single-problem solver program for the set-up output of ``scn``'s shape."""
    so = _setup_options(opts)

    def shapes(s, rs):
        w0, p0, prm, certificate = _setup_one(s, so)
        return w0, p0, problem.solver_params(_with_robust(prm, opts, rs), opts), certificate

    # placed as the set-up's outputs will be (committed to the default device)
    dev = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    abstract = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=dev),
                                      jax.eval_shape(shapes, scn, robust))
    args = (*abstract, cfg)
    return _program(opts, cfg, False, args).lower(*args).compile()


_EXECUTABLES: dict = programs.holds({})


def _executable(fn, static, args: tuple):
    """``fn`` lowered and compiled for these arguments, kept per (static, argument shapes);
    returns (executable, seconds spent compiling it now: 0 when kept)."""
    key = (static, str(jax.tree_util.tree_structure(args)),
           tuple((jnp.shape(a), jnp.result_type(a).name) for a in jax.tree_util.tree_leaves(args)))
    if key in _EXECUTABLES:
        return _EXECUTABLES[key], 0.0
    t0 = time.perf_counter()
    _EXECUTABLES[key] = fn.lower(*args).compile()
    return _EXECUTABLES[key], time.perf_counter() - t0


def timed_solve(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                repeats: int = 1, guess="septic") -> tuple[Solution, float, float]:
    """Solve and time: returns (solution, compile seconds, median solve seconds).

    The set-up and solver executables are kept per (options, solver statics, argument
    shapes): problems that share them (with a feature table the solver program serves every
    path shape) report their compile time once and 0 afterwards. With the compile cache on, the
    "compile" of a later process is the load of the stored program. The solve time covers
    both programs (and the scaling of ``guess``, which :func:`solve_ocp` describes; a
    "bound" guess is built once, before the timed runs, and its SOCP is not timed).
    """
    scn = arms.ensure_ik(scn)
    scn_u = scn.unlabelled()
    guess = _guess(scn, opts, guess)
    setup, t_setup = _executable(_setup_program(opts, False, scn_u), ("setup", _setup_options(opts)), (scn_u,))

    def start():
        w0, p0, prm, certificate = setup(scn_u)
        if guess is not None:
            w0, p0 = problem.scaled_guess(scn_u, opts, prm.scales, guess.t_e, guess.x, guess.u)
        return w0, p0, prm, certificate

    w0, p0, prm, certificate = start()
    args = (w0, p0, problem.solver_params(prm, opts), certificate, cfg)
    core, t_core = _executable(_program(opts, cfg, False, args), ("core", opts, _cfg_key(cfg)), args)
    times = []
    sol = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        w0, p0, prm, certificate = start()
        sol = jax.block_until_ready(core(w0, p0, problem.solver_params(prm, opts), certificate, cfg))
        times.append(time.perf_counter() - t0)
    return _with_scenario(sol, scn), t_setup + t_core, float(np.median(times))


def plan(scenario: Scenario | str, variant: str = "const", *, N: int = 100, constraint_points: int = 4,
         formulation: str = "reduced", config: SolverConfig = SolverConfig(), verify: bool = True) -> Solution:
    """Plan one motion with the JAX solver and re-check it on the fine grid.

    ``scenario``: a :class:`Scenario`, a bundled name ("3D1", "3D2", "6D1", "6D2") or a
    TOML path. Returns the :class:`Solution`; with ``verify`` its ``verification`` (the
    worst violation of each constraint group over 4001 instants) is already computed, and
    ``sol.verified`` says whether the plan converged and passed that check.

    >>> sol = jaxgrasp.plan("3D1", "vary")
    >>> float(sol.t_e), sol.status_enum.label, sol.verification.worst()
    """
    from jaxgrasp.scenario import load_scenario

    scn = load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario
    if not isinstance(scn, Scenario):
        raise TypeError(f"plan: scenario must be a Scenario, a bundled name or a path, not {type(scn).__name__}")
    opts = OCPOptions(variant=variant, formulation=formulation, N=N, constraint_points=constraint_points)
    sol = jax.block_until_ready(solve_ocp(scn, opts, config))
    if verify:
        sol.verification  # noqa: B018 (computed now, kept on the object)
    return sol


def solution_to_numpy(sol: Solution) -> Solution:
    return jax.tree_util.tree_map(np.asarray, sol)


# the pytree node types of a solver program's arguments and result (exported programs)
_PYTREE_TYPES = (Scenario, SolverConfig, Solution, Multipliers, Residuals, Params, Scales, RobustSet)


# the batched entry points live in jaxgrasp.batch (which imports this module)
_BATCH_NAMES = frozenset({"solve_ocp_batch", "batch_size", "solve_ocp_sharded", "solve_ocp_many", "solve_each",
                          "stack_scenarios", "broadcast_scenario", "_sharded", "_solve_batched"})


def __getattr__(name: str):
    if name in _BATCH_NAMES:
        from jaxgrasp import batch

        return getattr(batch, name)
    raise AttributeError(f"module 'jaxgrasp.planner' has no attribute {name!r}")

"""The two compiled programs of a plan and their plumbing: the set-up program (initial
guess, scales, the tabulated IK and path geometry, the static certificate; one per path
shape) and the solver program (one per options and solver statics), through the store of
exported programs, compiled ahead on a thread beside the set-up's compilation, and kept
per argument shapes for timed solves."""

from __future__ import annotations

import dataclasses
import functools
import logging
import threading
import time
from typing import Any

import jax
import jax.numpy as jnp

from jaxgrasp.model.scenario import Scenario
from jaxgrasp.model.uncertainty import RobustSet
from jaxgrasp.nlp import Multipliers, Residuals, SolverConfig, solve_nlp
from jaxgrasp.nlp.compact import solve_nlp_compacted
from jaxgrasp.ocp import problem
from jaxgrasp.ocp.problem import OCPOptions, Params, Scales
from jaxgrasp.runtime import programs
from jaxgrasp.planning import solution
from jaxgrasp.planning.solution import Solution


def setup_one(scn: Scenario, opts: OCPOptions):
    """The part of a solve that depends on the path's shape: initial guess, scales, feature
    table (the IK and path geometry, tabulated once) and the static certificate."""
    w0, p0, prm = problem.initial_guess(scn, opts)
    return w0, p0, prm, problem.static_infeasible(scn, opts.eps)


def solver_inputs(opts: OCPOptions, cfg: SolverConfig):
    """(cfg, nlp, fixed mask, node data) of the solver program for these options."""
    if cfg.second_order is None:
        # Gauss-Newton curvature in the constraints (see SolverConfig.second_order): fewer
        # Newton steps than the exact curvature on the reduced form, and the only one that
        # compiles in reasonable time on the full form (RK4 of J^-1 xi)
        cfg = dataclasses.replace(cfg, second_order=False)
    if cfg.reg_update is None:
        cfg = dataclasses.replace(cfg, reg_update="nielsen" if opts.formulation == "full" else "classic")
    return cfg, problem.build_nlp(opts), jnp.asarray(problem.fixed_mask(opts)), jnp.arange(opts.N + 1)


def core_one(w0, p0, prm: Params, certificate, opts: OCPOptions, cfg: SolverConfig) -> Solution:
    """The iterations, from the set-up's output (for the reduced form with a feature table,
    independent of the path's shape: :func:`problem.solver_params`)."""
    cfg, nlp, fixed, data = solver_inputs(opts, cfg)
    # holding the box at rest at an end already needs more than fp_max: no iterations
    res = solve_nlp(nlp, w0, p0, fixed, data, prm, cfg, skip=certificate)
    return solution.from_result(res, prm, certificate, opts)


def core_queue(w0, p0, prm: Params, certificate, opts: OCPOptions, cfg: SolverConfig, slots: int) -> Solution:
    """A batch of set-up outputs solved ``slots`` at a time, finished problems making way for
    waiting ones (:func:`jaxgrasp.nlp.compact.solve_nlp_compacted`): same plans as the vmapped
    :func:`core_one`, without the batch waiting on its slowest problem."""
    cfg, nlp, fixed, data = solver_inputs(opts, cfg)
    res, _ = solve_nlp_compacted(nlp, w0, p0, fixed, data, prm, cfg, certificate, slots=slots)
    return jax.vmap(lambda r, q, c: solution.from_result(r, q, c, opts))(res, prm, certificate)


def setup_options(opts: OCPOptions) -> OCPOptions:
    """The options the set-up depends on (not the variant nor the constraint points), so
    const and vary plans on one path share a set-up program."""
    return dataclasses.replace(opts, variant="const", constraint_points=1, robust=0)


@functools.lru_cache(maxsize=None)
def setup_fn(opts: OCPOptions, batched: bool):
    def run(scn):
        return setup_one(scn, opts)

    return jax.jit(jax.vmap(run) if batched else run)


@functools.lru_cache(maxsize=None)
def core_fn(opts: OCPOptions, cfg_static: tuple, batched: bool, slots: int | None = None):
    return jax.jit(core_body(opts, batched, slots))


def core_body(opts: OCPOptions, batched: bool, slots: int | None):
    """The solver program's function: one problem, a vmapped batch, or (``slots``) a queue."""
    def run(w0, p0, prm, certificate, cfg):
        return core_one(w0, p0, prm, certificate, opts, cfg)

    if batched and slots:
        return lambda w0, p0, prm, certificate, cfg: core_queue(w0, p0, prm, certificate, opts, cfg, slots)
    return jax.vmap(run, in_axes=(0, 0, 0, 0, None)) if batched else run


def cfg_key(cfg: SolverConfig) -> tuple:
    """The config's static fields (those that select a compiled program)."""
    return tuple(getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.metadata.get("static"))


log = logging.getLogger("jaxgrasp")


# cold trace + XLA compile of one program on a 2-core CPU (benchmarks/results/end_to_end.md;
# the full form: solver_vs_casadi_full.md, 32-36 s)
COMPILE_ESTIMATE_S = {"setup": 30.0, "reduced": 30.0, "full": 60.0}


def announce_core(opts: OCPOptions, batched: bool):
    def say():
        est = COMPILE_ESTIMATE_S[opts.formulation]
        log.info("compiling the N = %d %s %s solver program%s (first run only, ~%.0f s or more on a "
                 "2-core CPU; later runs load it from the cache)", opts.N, opts.formulation, opts.variant,
                 " (batched)" if batched else "", est)
    return say


def announce_setup(opts: OCPOptions, scn: Scenario, batched: bool):
    def say():
        log.info("compiling the problem set-up for paths of %d control points%s (first run only, "
                 "~%.0f s or more on a 2-core CPU)", scn.n_ctrl, " (batched)" if batched else "",
                 COMPILE_ESTIMATE_S["setup"])
    return say


def through_store(name: str, fn, static, args: tuple, announce, storable: bool = True):
    """``fn`` from the store of exported programs when the compile cache is on
    (:mod:`jaxgrasp.runtime.programs`), else ``fn`` itself (a plain jit). ``storable`` False: ``fn``
    itself always (a program with host callbacks, e.g. the solver's verbose printing, cannot
    be exported)."""
    return programs.stored(name, fn, static, args, PYTREE_TYPES, announce) if storable else fn


def setup_program(opts: OCPOptions, batched: bool, scn: Scenario):
    so = setup_options(opts)
    return through_store("setup_batch" if batched else "setup", setup_fn(so, batched), (so,), (scn,),
                          announce_setup(opts, scn, batched))


def solver_program(opts: OCPOptions, cfg: SolverConfig, batched: bool, args: tuple, slots: int | None = None):
    """The solver program for these options and argument shapes (``args`` = the set-up's
    output with :func:`problem.solver_params`, then ``cfg``); ``slots``: a queue program."""
    if batched and slots:
        return through_store("solve_ocp_queue", core_fn(opts, cfg_key(cfg), True, slots),
                              (opts, cfg_key(cfg), slots), args, announce_core(opts, True), not cfg.verbose)
    return through_store("solve_ocp_batch" if batched else "solve_ocp", core_fn(opts, cfg_key(cfg), batched),
                          (opts, cfg_key(cfg)), args, announce_core(opts, batched), not cfg.verbose)


def guess_of(scn: Scenario, opts: OCPOptions, guess) -> Any:
    """``guess`` as a :class:`jaxgrasp.planning.warm_start.InitialGuess`, or None for the set-up's
    septic guess ("septic"; also "bound" where the bound finds no motion)."""
    if guess is None or (isinstance(guess, str) and guess == "septic"):
        return None
    if isinstance(guess, str):
        if guess != "bound":
            raise ValueError(f"guess = {guess!r}: expected 'septic', 'bound' or an InitialGuess")
        from jaxgrasp.planning import warm_start

        return warm_start.bound_guess(scn, opts)
    return guess


def with_robust(prm: Params, opts: OCPOptions, robust: RobustSet | None) -> Params:
    """The parameters with the realisations of a robust problem (``opts.robust`` of them)."""
    count = 0 if robust is None else robust.count
    if count != opts.robust:
        raise ValueError(f"robust: {count} realisations given for OCPOptions(robust={opts.robust})")
    return prm if robust is None else dataclasses.replace(prm, robust=robust)


def core_args(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, batched: bool, guess=None,
               robust: RobustSet | None = None) -> tuple:
    """Run the set-up program; the solver program's arguments (with ``guess``, an
    InitialGuess of one problem, in place of the septic w0, p0 and in the same scaling;
    ``robust``: the realisations of a robust problem, batched like ``scn``)."""
    w0, p0, prm, certificate = setup_program(opts, batched, scn)(scn)
    prm = with_robust(prm, opts, robust)
    if guess is not None:
        if batched:
            raise ValueError("guess: one InitialGuess serves an unbatched solve only")
        w0, p0 = problem.scaled_guess(scn, opts, prm.scales, guess.t_e, guess.x, guess.u)
    return (w0, p0, problem.solver_params(prm, opts), certificate, cfg)


AHEAD: dict[Any, Any] = programs.holds({})


AHEAD_LOCK = threading.Lock()


def compile_ahead(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, robust: RobustSet | None = None):
    """The solver program compiled from the set-up's output shapes on a thread of its own,
    beside the set-up program's compilation: a first plan waits for the longer of the two,
    not for their sum (the sweep's cold run, benchmarks/end_to_end.py). Returns a Future of
    the compiled executable, or None where the set-up program is already stored (a warm
    process: loading both one after the other is quicker than tracing the set-up's shapes)."""
    so = setup_options(opts)
    shared = opts.formulation == "reduced" and opts.feature_pieces > 0     # one program for every shape
    key = (opts, cfg_key(cfg)) if shared else (opts, cfg_key(cfg), scn.shape_key())
    with AHEAD_LOCK:
        if key in AHEAD:
            return AHEAD[key]
        if programs.enable_persistent_cache() is not None and programs.is_stored("setup", (so,), (scn,)):
            return None
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(1)
        AHEAD[key] = fut = pool.submit(solver_program_ahead, scn, opts, cfg, robust)
        pool.shutdown(wait=False)
    return fut


def solver_program_ahead(scn: Scenario, opts: OCPOptions, cfg: SolverConfig, robust: RobustSet | None = None):
    """The compiled single-problem solver program for the set-up output of ``scn``'s shape."""
    so = setup_options(opts)

    def shapes(s, rs):
        w0, p0, prm, certificate = setup_one(s, so)
        return w0, p0, problem.solver_params(with_robust(prm, opts, rs), opts), certificate

    # placed as the set-up's outputs will be (committed to the default device)
    dev = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    abstract = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=dev),
                                      jax.eval_shape(shapes, scn, robust))
    args = (*abstract, cfg)
    return solver_program(opts, cfg, False, args).lower(*args).compile()


def stored_solver_args(setup_call, opts: OCPOptions, cfg: SolverConfig) -> tuple | None:
    """The single-problem solver program's abstract arguments, from the result type of the
    stored set-up program ``setup_call`` (no trace of the set-up), where the solver program
    is stored too; else None. A warm process then loads the two programs side by side
    (the warm ``solve`` of benchmarks/end_to_end.py)."""
    out = programs.output_shapes(setup_call)
    if out is None:
        return None
    w0, p0, prm, certificate = out
    dev = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    place = lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=dev)
    prm = jax.eval_shape(lambda q: problem.solver_params(q, opts), prm)
    args = (*jax.tree_util.tree_map(place, (w0, p0, prm, certificate)), cfg)
    return args if programs.is_stored("solve_ocp", (opts, cfg_key(cfg)), args) else None


EXECUTABLES: dict = programs.holds({})


def executable(fn, static, args: tuple):
    """``fn`` lowered and compiled for these arguments, kept per (static, argument shapes);
    returns (executable, seconds spent compiling it now: 0 when kept)."""
    key = (static, str(jax.tree_util.tree_structure(args)),
           tuple((jnp.shape(a), jnp.result_type(a).name) for a in jax.tree_util.tree_leaves(args)))
    if key in EXECUTABLES:
        return EXECUTABLES[key], 0.0
    t0 = time.perf_counter()
    EXECUTABLES[key] = fn.lower(*args).compile()
    return EXECUTABLES[key], time.perf_counter() - t0


# the pytree node types of a solver program's arguments and result (exported programs)
PYTREE_TYPES = (Scenario, SolverConfig, Solution, Multipliers, Residuals, Params, Scales, RobustSet)

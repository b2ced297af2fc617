"""Plan a grasped motion: build the OCP of :mod:`jaxgrasp.ocp.problem` and solve it.

``solve_ocp(scn, OCPOptions(...))`` returns a :class:`Solution` (trajectory, t_e,
multipliers, KKT residuals, status). ``solve_ocp_batch`` (:mod:`jaxgrasp.planning.batch`) solves a stacked batch of scenarios (any numeric field may differ: mu, mass,
com_offset, fp_max, path control points of one shape, ...) through a single compilation of
the vmapped solver.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.model.uncertainty import RobustSet
from jaxgrasp.nlp import SolverConfig
from jaxgrasp.ocp import problem
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import compiled, solution
from jaxgrasp.planning.solution import Solution


def solve_ocp(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
              guess="septic", robust: RobustSet | None = None) -> Solution:
    """Solve one OCP: a set-up program per path shape, a solver program per options (the
    reduced form's serves paths of every shape); compiled once, across processes with the
    cache on. An unresolved scenario gets its IK branches first (:func:`arms.ensure_ik`).

    ``guess``: "septic" (the set-up's, :func:`problem.initial_guess`), "bound" (from the
    convex bound's profile, :mod:`jaxgrasp.planning.warm_start`: a host SOCP first) or an
    :class:`jaxgrasp.planning.warm_start.InitialGuess`; the guess changes no program. ``robust``: the
    realisations of a robust problem (``opts.robust`` of them, :mod:`jaxgrasp.planning.robust`)."""
    scn = arms.ensure_ik(scn)
    plain = scn.unlabelled()
    ahead = compiled.compile_ahead(plain, opts, cfg, robust)
    args = compiled.core_args(plain, opts, cfg, False, compiled.guess_of(scn, opts, guess), robust)
    exe = ahead.result() if ahead is not None else None
    if exe is not None:
        try:
            return solution.with_scenario(exe(*args), scn)
        except TypeError:   # arguments typed unlike the ones it was compiled for (e.g. an int option)
            pass
    return solution.with_scenario(compiled.solver_program(opts, cfg, False, args)(*args), scn)


def timed_solve(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                repeats: int = 1, guess="septic", alongside=None) -> tuple[Solution, float, float]:
    """Solve and time: returns (solution, compile seconds, median solve seconds).

    The set-up and solver executables are kept per (options, solver statics, argument
    shapes): problems that share them (with a feature table the solver program serves every
    path shape) report their compile time once and 0 afterwards. With the compile cache on, the
    "compile" of a later process is the load of the stored program. The solve time covers
    both programs (and the scaling of ``guess``, which :func:`solve_ocp` describes; a
    "bound" guess is built once, before the timed runs, and its SOCP is not timed).
    ``alongside``: a function run on a thread while the set-up and solver programs compile
    or load (finished before the timed runs), e.g. the load of the fine-grid check's program.
    Where both programs are stored, the solver program loads on a thread of its own beside
    the set-up's (its argument types from the stored set-up program).
    """
    scn = arms.ensure_ik(scn)
    scn_u = scn.unlabelled()
    guess = compiled.guess_of(scn, opts, guess)
    setup_call = compiled.setup_program(opts, False, scn_u)
    core_static = ("core", opts, compiled.cfg_key(cfg))
    # a warm process: the solver program (and ``alongside``) loads on threads beside the set-up
    early = compiled.stored_solver_args(setup_call, opts, cfg) if guess is None else None
    pool = ThreadPoolExecutor(2) if early is not None or alongside is not None else None
    side = pool.submit(alongside) if alongside is not None else None
    ahead = (pool.submit(compiled.executable, compiled.solver_program(opts, cfg, False, early), core_static, early)
             if early is not None else None)
    if pool is not None:
        pool.shutdown(wait=False)
    setup, t_setup = compiled.executable(setup_call, ("setup", compiled.setup_options(opts)), (scn_u,))

    def start():
        w0, p0, prm, certificate = setup(scn_u)
        if guess is not None:
            w0, p0 = problem.scaled_guess(scn_u, opts, prm.scales, guess.t_e, guess.x, guess.u)
        return w0, p0, prm, certificate

    w0, p0, prm, certificate = start()
    args = (w0, p0, problem.solver_params(prm, opts), certificate, cfg)
    t_ahead = ahead.result()[1] if ahead is not None else 0.0
    core, t_core = compiled.executable(compiled.solver_program(opts, cfg, False, args), core_static, args)
    t_core += t_ahead
    if side is not None:
        side.result()
    times = []
    sol = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        w0, p0, prm, certificate = start()
        sol = jax.block_until_ready(core(w0, p0, problem.solver_params(prm, opts), certificate, cfg))
        times.append(time.perf_counter() - t0)
    return solution.with_scenario(sol, scn), t_setup + t_core, float(np.median(times))


def plan(scenario: Scenario | str, variant: str = "const", *, N: int = 100, constraint_points: int = 4,
         formulation: str = "reduced", config: SolverConfig = SolverConfig(), verify: bool = True,
         certify: bool = True) -> Solution:
    """Plan one motion with the JAX solver, re-check it on the fine grid and certify it.

    ``scenario``: a :class:`Scenario`, a bundled name ("3D1", "3D2", "6D1", "6D2") or a
    TOML path. Returns the :class:`Solution`; with ``verify`` its ``verification`` (the
    worst violation of each constraint group over 4001 instants, and the certificate: bounds
    over the whole motion) is already computed, ``sol.verified`` says whether the plan
    converged and passed that check and ``sol.certified`` whether its certificate holds.
    ``certify`` (with ``verify`` and more than one constraint point per interval): a plan whose certificate
    fails is re-solved with backed-off rows until it holds
    (:func:`jaxgrasp.planning.certified.tighten`); node-only plans are returned as solved.

    >>> sol = jaxgrasp.plan("3D1", "vary")
    >>> float(sol.t_e), sol.status_enum.label, sol.verification.worst()
    """
    from jaxgrasp.model.scenario import load_scenario

    scn = load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario
    if not isinstance(scn, Scenario):
        raise TypeError(f"plan: scenario must be a Scenario, a bundled name or a path, not {type(scn).__name__}")
    opts = OCPOptions(variant=variant, formulation=formulation, N=N, constraint_points=constraint_points)
    sol = jax.block_until_ready(solve_ocp(scn, opts, config))
    if verify and certify and constraint_points > 1 and sol.converged:
        from jaxgrasp.planning.certified import tighten

        sol, _ = tighten(sol, config)
    if verify:
        sol.verification  # noqa: B018 (computed now, kept on the object)
    return sol

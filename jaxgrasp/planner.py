"""Plan a grasped motion: build the OCP of :mod:`jaxgrasp.problem` and solve it.

``solve_ocp(scn, OCPOptions(...))`` returns a :class:`Solution` (trajectory, t_e,
multipliers, KKT residuals, status). ``solve_ocp_batch`` solves a stacked batch of
scenarios (any numeric field may differ: mu, mass, com_offset, fp_max, path control points
of one shape, ...) through a single compilation of the vmapped solver.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp import arms, problem, programs
from jaxgrasp.problem import OCPOptions, Params, Scales
from jaxgrasp.scenario import Scenario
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
    x: Float[Array, "*b N+1 nx"]
    """node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot (, q_l, q_r)]."""
    u: Float[Array, "*b N 2"]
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


def _solve_one(scn: Scenario, opts: OCPOptions, cfg: SolverConfig) -> Solution:
    if cfg.second_order is None:
        # Gauss-Newton curvature in the constraints (see SolverConfig.second_order): fewer
        # Newton steps than the exact curvature on the reduced form, and the only one that
        # compiles in reasonable time on the full form (RK4 of J^-1 xi)
        cfg = dataclasses.replace(cfg, second_order=False)
    nlp = problem.build_nlp(opts)
    w0, p0, prm = problem.initial_guess(scn, opts)
    fixed = jnp.asarray(problem.fixed_mask(opts))
    data = jnp.arange(opts.N + 1)
    # holding the box at rest at an end already needs more than fp_max: no iterations
    certificate = problem.static_infeasible(scn, opts.eps)
    res = solve_nlp(nlp, w0, p0, fixed, data, prm, cfg, skip=certificate)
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
        rho=res.rho, pbm=res.pbm, params=dataclasses.replace(prm, features=None),
        static_infeasible=certificate, options=opts,
    )


@functools.lru_cache(maxsize=None)
def _compiled(opts: OCPOptions, cfg_static: tuple, batched: bool):
    def run(scn, cfg):
        return _solve_one(scn, opts, cfg)

    if batched:
        run_b = jax.vmap(run, in_axes=(0, None))
        return jax.jit(run_b)
    return jax.jit(run)


def _cfg_key(cfg: SolverConfig) -> tuple:
    """The config's static fields (those that select a compiled program)."""
    return tuple(getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.metadata.get("static"))


log = logging.getLogger("jaxgrasp")

# cold trace + XLA compile of one program on a 2-core CPU (benchmarks/results/end_to_end.md:
# three reduced N = 100 programs in a 536 s sweep; solver_vs_casadi_full.md: 200-350 s)
_COMPILE_ESTIMATE_S = {"reduced": 120.0, "full": 300.0}


def _announce(opts: OCPOptions, batched: bool):
    def say():
        est = _COMPILE_ESTIMATE_S[opts.formulation]
        log.info("compiling the N = %d %s %s program%s (first run only, ~%.0f s or more on a 2-core "
                 "CPU; later runs load it from the cache)", opts.N, opts.formulation, opts.variant,
                 " (batched)" if batched else "", est)
    return say


def _relabel(sol: Solution, scn: Scenario) -> Solution:
    labelled = dataclasses.replace(sol.params.scn, name=scn.name, source=scn.source)
    return dataclasses.replace(sol, params=dataclasses.replace(sol.params, scn=labelled))


def _program(opts: OCPOptions, cfg: SolverConfig, batched: bool, args: tuple):
    """The solver program for these options and argument shapes: from the store of exported
    programs when the compile cache is on (:mod:`jaxgrasp.programs`), else a plain jit."""
    fn = _compiled(opts, _cfg_key(cfg), batched)
    if programs.enable_persistent_cache() is None:
        return fn
    programs.register_pytree_types(*_PYTREE_TYPES)
    call, _ = programs.exported("solve_ocp_batch" if batched else "solve_ocp", fn,
                                (opts, _cfg_key(cfg)), args, announce=_announce(opts, batched))
    return call


def solve_ocp(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig()) -> Solution:
    """Solve one OCP (compiled once per (options, shape), across processes with the cache on)."""
    scn = arms.ensure_ik(scn)
    args = (scn.unlabelled(), cfg)
    return _relabel(_program(opts, cfg, False, args)(*args), scn)


def solve_ocp_batch(scns: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig()) -> Solution:
    """Solve a batch: ``scns`` is a Scenario whose array leaves carry a leading batch axis."""
    args = (scns.unlabelled(), cfg)
    return _relabel(_program(opts, cfg, True, args)(*args), scns)


def batch_size(scns: Scenario) -> int:
    """Leading (batch) axis length of a stacked Scenario."""
    return int(jnp.shape(scns.mass)[0])


@functools.lru_cache(maxsize=None)
def _sharded(opts: OCPOptions, cfg_static: tuple, devices: tuple):
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    P = jax.sharding.PartitionSpec

    def run(scn, cfg):
        return _solve_one(scn, opts, cfg)

    run_b = jax.vmap(run, in_axes=(0, None))
    return jax.jit(jax.shard_map(run_b, mesh=mesh, in_specs=(P("batch"), P()), out_specs=P("batch"),
                                 check_vma=False))


def solve_ocp_sharded(scns: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                      devices=None) -> Solution:
    """Solve a stacked batch split over ``devices`` (default: every local device).

    Each device solves its share of the batch with its own vmapped loops
    (``jax.shard_map`` over a one-axis mesh): no device waits on another's iterations. The
    batch is padded to a multiple of the device count by repeating its last problem; the
    pads are dropped from the result. With one device this is :func:`solve_ocp_batch`.
    """
    devices = tuple(jax.devices() if devices is None else devices)
    B = batch_size(scns)
    if len(devices) == 1:
        with jax.default_device(devices[0]):
            return solve_ocp_batch(jax.device_put(scns, devices[0]), opts, cfg)
    pad = (-B) % len(devices)
    if pad:
        scns = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]), scns)
    sol = _relabel(_sharded(opts, _cfg_key(cfg), devices)(scns.unlabelled(), cfg), scns)
    if pad:
        sol = jax.tree_util.tree_map(lambda a: a[:B], sol)
    return sol


def stack_scenarios(scns: list[Scenario]) -> Scenario:
    """Stack scenarios of one shape into a batched Scenario (leading axis)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scns)


def broadcast_scenario(scn: Scenario, size: int, **fields: Any) -> Scenario:
    """A batch of ``size`` copies of ``scn`` with some fields given per element."""
    base = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (size,) + jnp.shape(x)), scn)
    conv = {}
    for k, v in fields.items():
        arr = jnp.asarray(v, dtype=jnp.float64)
        conv[k] = jnp.broadcast_to(arr.reshape((size,) + (1,) * (getattr(scn, k).ndim) if arr.ndim == 1 else arr.shape),
                                   (size,) + getattr(scn, k).shape)
    return dataclasses.replace(base, **conv)


_EXECUTABLES: dict = {}


def timed_solve(scn: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                repeats: int = 1) -> tuple[Solution, float, float]:
    """Solve and time: returns (solution, compile seconds, median solve seconds).

    The executable is kept per (options, solver statics, argument shapes): scenarios of
    one shape (e.g. the four bundled ones) share one compilation, whose time is reported
    for the first of them and as 0 for the others. With the compile cache on, the
    "compile" of a later process is the load of the stored program.
    """
    scn = arms.ensure_ik(scn)
    args = (scn.unlabelled(), cfg)
    key = (opts, _cfg_key(cfg), str(jax.tree_util.tree_structure(args)),
           tuple((jnp.shape(a), jnp.result_type(a).name) for a in jax.tree_util.tree_leaves(args)))
    t_compile = 0.0
    if key not in _EXECUTABLES:
        t0 = time.perf_counter()
        _EXECUTABLES[key] = _program(opts, cfg, False, args).lower(*args).compile()
        t_compile = time.perf_counter() - t0
    compiled = _EXECUTABLES[key]
    times = []
    sol = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        sol = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return _relabel(sol, scn), t_compile, float(np.median(times))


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
_PYTREE_TYPES = (Scenario, SolverConfig, Solution, Multipliers, Residuals, Params, Scales)

"""Many plans at once: stacked batches through the vmapped solver (one device or sharded
over several), problems of any path shapes as one batch, and single solves spread over the
CPU's cores. Each returns :class:`jaxgrasp.planning.planner.Solution` s; :mod:`jaxgrasp.planning.planner`
re-exports these names.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.planning import planner
from jaxgrasp.planning import compiled, solution
from jaxgrasp.planning.planner import Solution
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.uncertainty import RobustSet
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.nlp import SolverConfig


def solve_ocp_batch(scns: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                    slots: int | None = None, robust: RobustSet | None = None) -> Solution:
    """Solve a batch: ``scns`` is a Scenario whose array leaves carry a leading batch axis.

    ``slots``: solve that many at a time, a finished problem making way for the next
    (:mod:`jaxgrasp.nlp.compact`), instead of the whole batch in lockstep until its slowest
    problem stops; same plans either way. ``robust``: a robust problem's realisations, with
    the batch axis first."""
    args = compiled.core_args(scns.unlabelled(), opts, cfg, True, robust=robust)
    return solution.with_scenario(compiled.solver_program(opts, cfg, True, args, slots)(*args), scns)


def batch_size(scns: Scenario) -> int:
    """Leading (batch) axis length of a stacked Scenario."""
    return int(jnp.shape(scns.mass)[0])


@functools.lru_cache(maxsize=None)
def _sharded(opts: OCPOptions, cfg_static: tuple, devices: tuple, slots: int | None = None):
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    P = jax.sharding.PartitionSpec
    run_b = compiled.core_body(opts, True, slots)
    fn = jax.jit(jax.shard_map(run_b, mesh=mesh, in_specs=(P("batch"),) * 4 + (P(),), out_specs=P("batch"),
                               check_vma=False))
    split = jax.sharding.NamedSharding(mesh, P("batch"))
    whole = jax.sharding.NamedSharding(mesh, P())

    def call(w0, p0, prm, certificate, cfg):
        # the set-up's output lies on one device: spread it over the mesh first
        batched = jax.device_put((w0, p0, prm, certificate), split)
        return fn(*batched, jax.device_put(cfg, whole))

    return call


def solve_ocp_sharded(scns: Scenario, opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                      devices=None, slots: int | None = None) -> Solution:
    """Solve a stacked batch split over ``devices`` (default: every local device).

    The set-up runs as one vmapped program; then each device solves its share of the batch
    with its own vmapped loops (``jax.shard_map`` over a one-axis mesh): no device waits on
    another's iterations. The batch is padded to a multiple of the device count by
    repeating its last problem; the pads are dropped from the result. With one device this
    is :func:`solve_ocp_batch`. ``slots``: per device, as in :func:`solve_ocp_batch`.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    if len(devices) == 1:
        with jax.default_device(devices[0]):
            return solve_ocp_batch(jax.device_put(scns, devices[0]), opts, cfg, slots)
    args = compiled.core_args(scns.unlabelled(), opts, cfg, True)
    sol = _solve_batched(args[:4], opts, cfg, devices, slots)
    return solution.with_scenario(sol, scns)


def _solve_batched(batched: tuple, opts: OCPOptions, cfg: SolverConfig, devices: tuple,
                   slots: int | None = None) -> Solution:
    """The solver program on a batch of set-up outputs (w0, p0, prm, certificate), on one
    device or split over several; a batch that does not divide among the devices is padded
    with copies of its last problem, dropped from the result."""
    B = int(jnp.shape(batched[0])[0])
    pad = (-B) % len(devices)
    if pad:
        batched = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]), batched)
    args = (*batched, cfg)
    if len(devices) == 1:
        with jax.default_device(devices[0]):
            sol = compiled.solver_program(opts, cfg, True, args, slots)(*args)
    else:
        sol = _sharded(opts, compiled.cfg_key(cfg), devices, slots)(*args)
    return jax.tree_util.tree_map(lambda a: a[:B], sol) if pad else sol


def solve_ocp_many(scns: list[Scenario], opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
                   devices=None, slots: int | None = None) -> list[Solution]:
    """Solve problems on paths of any shapes (control-point counts, degrees) as one batch.

    The set-up runs once per path shape (a vmapped program each); the solver program, which
    with a feature table (``feature_pieces`` > 0) does not depend on the path's shape, then
    solves every problem in one batch, split over ``devices`` (default: every local device) as
    :func:`solve_ocp_sharded` does. Without a table each shape group is its own batch.
    ``slots``: solve that many at a time per device (:func:`solve_ocp_batch`).
    Returns one unbatched :class:`Solution` per scenario, in order, with host (numpy) arrays.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    scns = [arms.ensure_ik(s) for s in scns]
    groups: dict[Any, list[int]] = {}
    for i, scn in enumerate(scns):
        groups.setdefault(scn.unlabelled().shape_key(), []).append(i)
    if opts.feature_pieces == 0:
        out: list[Solution | None] = [None] * len(scns)
        for idx in groups.values():
            sol = jax.device_get(solve_ocp_sharded(stack_scenarios([scns[i] for i in idx]), opts, cfg, devices,
                                                   slots))
            for j, i in enumerate(idx):
                out[i] = solution.with_scenario(jax.tree_util.tree_map(lambda a: a[j], sol), scns[i])
        return out
    order = [i for idx in groups.values() for i in idx]
    parts = [compiled.core_args(stack_scenarios([scns[i].unlabelled() for i in idx]), opts, cfg, True)[:4]
             for idx in groups.values()]
    batched = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts)
    sol = _solve_batched(batched, opts, cfg, devices, slots)
    sol = jax.device_get(sol)   # one transfer, then host slices
    out = [None] * len(scns)
    for j, i in enumerate(order):
        out[i] = solution.with_scenario(jax.tree_util.tree_map(lambda a: a[j], sol), scns[i])
    return out


def solve_each(scns: list[Scenario], opts: OCPOptions = OCPOptions(), cfg: SolverConfig = SolverConfig(),
               workers: int | None = None, on_result=None) -> list[Solution]:
    """Solve problems one by one with the single-problem program, ``workers`` at a time
    (default: one per CPU core the process may use); a list of host (numpy) Solutions in order.

    On a CPU one solve keeps about one core busy, and XLA runs programs dispatched from
    several threads at once: on 2 cores two threads solve the bundled mu sweep 1.8x as fast
    as one (``benchmarks/end_to_end.py``). The first problem is solved alone: it compiles (or
    loads) the solver program, which paths of every shape share (with a feature table), while
    the other shapes' set-up programs compile beside it; then the rest, ``workers`` at a time.
    (Without a table, ``feature_pieces = 0``, the solver program depends on the shape: there
    the first problem of each shape is solved alone.) ``on_result(i, solution, seconds)`` is called in queue order as
    results arrive (``seconds``: that solve's wall time, overlapping others').
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    if not scns:
        return []
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)

    def one(j):
        t0 = time.perf_counter()
        sol = jax.device_get(jax.block_until_ready(planner.solve_ocp(scns[j], opts, cfg)))
        return sol, time.perf_counter() - t0

    out: list[tuple[Solution, float] | None] = [None] * len(scns)
    shapes: dict[Any, int] = {}
    for i, scn in enumerate(scns):
        shapes.setdefault(scn.unlabelled().shape_key(), i)
    reported = 0

    def report():
        nonlocal reported
        while reported < len(out) and out[reported] is not None:
            if on_result is not None:
                on_result(reported, *out[reported])
            reported += 1

    firsts = list(shapes.values())
    with ThreadPoolExecutor(max(1, int(workers))) as ex:
        # the other shapes' set-up programs compile (or load) while the first problem
        # compiles the solver program they all share (with a feature table)
        if opts.feature_pieces == 0:
            for i in firsts:
                out[i] = one(i)
                report()
        else:
            ready = [ex.submit(compiled.core_args, arms.ensure_ik(scns[i]).unlabelled(), opts, cfg, False)
                     for i in firsts[1:]]
            out[firsts[0]] = one(firsts[0])
            for f in ready:
                f.result()
        rest = [i for i in range(len(scns)) if out[i] is None]
        for i, res in zip(rest, ex.map(one, rest)):
            out[i] = res
            report()
    report()
    return [sol for sol, _ in out]


def stack_scenarios(scns: list[Scenario]) -> Scenario:
    """Stack scenarios of one shape into a batched Scenario (leading axis).

    Concrete leaves are stacked on the host, one transfer per field: ``jnp.stack`` of B arrays
    compiles a B-operand concatenate, superlinear in B (41 s for 2,048 scenarios on a 2-core
    CPU, where the host stack takes 0.15 s). Traced leaves (inside a transformation) stack with
    ``jnp.stack``."""
    def stack(*xs):
        if any(isinstance(x, jax.core.Tracer) for x in xs):
            return jnp.stack(xs)
        return jnp.asarray(np.stack([np.asarray(x) for x in xs]))

    return jax.tree_util.tree_map(stack, *scns)


def broadcast_scenario(scn: Scenario, size: int, **fields: Any) -> Scenario:
    """A batch of ``size`` copies of ``scn`` with some fields given per element."""
    base = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (size,) + jnp.shape(x)), scn)
    conv = {}
    for k, v in fields.items():
        arr = jnp.asarray(v, dtype=jnp.float64)
        conv[k] = jnp.broadcast_to(arr.reshape((size,) + (1,) * (getattr(scn, k).ndim) if arr.ndim == 1 else arr.shape),
                                   (size,) + getattr(scn, k).shape)
    return dataclasses.replace(base, **conv)

"""The sweep's back ends (CasADi + IPOPT; the JAX solver one problem after another, or as
vmapped batches sharded over the devices), each turning scenarios into
:class:`~jaxgrasp.ocp.plan.Plan` s, and the minimal-mu search on top of any of them.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from jaxgrasp.ocp.plan import Plan
from jaxgrasp.model.scenario import Scenario
from jaxgrasp.studies.sweep.grammar import SweepConfig


GPU_CHUNK = 4096
"""Problems per batched call on a GPU: the throughput grows with the batch up to 4,096
(benchmarks/results/gpu_runs.md)."""
CPU_CHUNK = 256
"""Problems per batched call on CPUs (execution=batch)."""
BATCH_MODEL_PASSES = 1
"""SolverConfig.model_passes of the sweep's batches on CPUs, where one pass is the faster
(the library default, 2, is the faster alone and on a GPU: benchmarks/results/gpu_runs.md)."""
GPU_BATCH_OPTIONS = dict(factor_attempts=1, factor_growth=100.0)
"""SolverConfig fields of the sweep's batches on a GPU: one factorisation try per Newton step and
the shift times 100 after a failure (a batch's retries run while any lane fails): the faster on
a GPU (benchmarks/results/gpu_runs.md)."""


def _on_gpu(devices) -> bool:
    """Any of ``devices`` is an accelerator (the GPU settings and chunk apply)."""
    return any(d.platform != "cpu" for d in devices)


def solver_settings(cfg: SweepConfig, devices=(), per_device: int = 1):
    """(SolverConfig, queue slots or None) of the JAX back end on ``devices`` for calls of
    ``per_device`` problems per device: the fastest measured for each (benchmarks/results/gpu_runs.md).
    On a GPU the unrolled cyclic reduction, for a batch through a queue of half the problems with
    :data:`GPU_BATCH_OPTIONS`; on CPUs, for
    a batch, lockstep with one active-set pass (under vmap every lane pays the passes of the
    lane that makes most); one problem alone, the defaults. ``cfg.solver_options`` goes on top."""
    from jaxgrasp.nlp.config import SolverConfig

    batched = per_device > 1
    if _on_gpu(devices):
        base = SolverConfig(linear_solver="cyclic-unrolled", **(GPU_BATCH_OPTIONS if batched else {}))
        slots = per_device // 2 if batched else None
    elif batched:
        base, slots = SolverConfig(model_passes=BATCH_MODEL_PASSES), None
    else:
        base, slots = SolverConfig(), None
    return SolverConfig.from_overrides(cfg.solver_options, base), slots


def sweep_options(cfg: SweepConfig, variant: str):
    """The OCPOptions of the sweep's solves of ``variant``."""
    from jaxgrasp.ocp.problem import OCPOptions

    return OCPOptions(variant=variant, formulation=cfg.formulation, N=cfg.N,
                      constraint_points=1 if cfg.node_only else 4)


class _CasadiBackend:
    """The CasADi + IPOPT reference, one NLP built per scenario and re-solved for each point."""

    def __init__(self, cfg: SweepConfig):
        from jaxgrasp import reference

        self.ref, self.cfg, self.built = reference, cfg, {}

    def describe(self) -> dict:
        """What solved the sweep's points (results.json's ``solver``)."""
        return {"back_end": "casadi", "execution": "single", "ipopt_options": self.ref.ipopt_options()}

    def solve(self, scn, variant):
        opts = sweep_options(self.cfg, variant)
        args = (variant, opts.formulation, opts.N, opts.constraint_points)
        key = (scn.source, variant)
        if key not in self.built:
            self.built[key] = self.ref.build_casadi_ocp(scn, *args)
        try:
            sol = self.ref.solve_casadi(scn, *args, built=self.built[key])
        except ValueError:  # the built NLP does not fit this point (e.g. another IK branch)
            self.built[key] = self.ref.build_casadi_ocp(scn, *args)
            sol = self.ref.solve_casadi(scn, *args, built=self.built[key])
        return sol.to_plan(scn, opts, verify=False)

    def solve_many(self, scns, variant, on_result=None) -> list[Plan]:
        out = []
        for s in scns:
            out.append(self.solve(s, variant))
            if on_result is not None:
                on_result(out[-1].converged)
        return out


class _JaxSingleBackend:
    """The compiled JAX solver, single problems, one per CPU core at a time (the CPU's fastest way: on two
    cores vmap gains no parallelism and a batch waits on its slowest problem;
    ``benchmarks/results/solver_vs_casadi.md``: a 64-mu batch at 1.1-1.6x IPOPT looped
    against ~4-5x for single solves)."""

    width = 1

    def __init__(self, cfg: SweepConfig):
        self.cfg = cfg
        self.solver_cfg = solver_settings(cfg)[0]
        self.certificates_s = 0.0
        """seconds of the static certificates checked before the solves (the sweep's timings)."""

    def describe(self) -> dict:
        """What solved the sweep's points (results.json's ``solver``)."""
        return {"back_end": "jax", "execution": "single", "solver_config": dataclasses.asdict(self.solver_cfg)}

    def solve_many(self, scns, variant, on_result=None) -> list[Plan]:
        from jaxgrasp.planning import batch
        from jaxgrasp.model.certificate import static_certificate

        opts = sweep_options(self.cfg, variant)
        out: list[Plan | None] = [None] * len(scns)
        todo = []
        for i, scn in enumerate(scns):
            t0 = time.perf_counter()
            cert = static_certificate(scn, opts.eps)
            self.certificates_s += time.perf_counter() - t0
            if cert.infeasible:  # no plan exists: nothing to compile or solve
                out[i] = Plan.certified(scn, opts, "jax", cert, time.perf_counter() - t0)
                if on_result is not None:
                    on_result(False)
            else:
                todo.append(i)

        def row(j, sol, dt):
            out[todo[j]] = plan = sol.to_plan(solve_time_s=dt)     # solve_each's Solutions are on the host
            if on_result is not None:
                on_result(plan.converged)

        # one solve per core at a time (batch.solve_each)
        batch.solve_each([scns[i] for i in todo], opts, self.solver_cfg, on_result=row)
        return out


class _JaxBackend:
    """The vmapped JAX solver, sharded over ``devices`` (default: every local device).

    Every call is padded to one fixed width (a multiple of the device count, at most
    ``chunk``), so a whole sweep — its grid and its minimal-mu search — runs on one
    compilation per problem shape.
    """

    def __init__(self, cfg: SweepConfig, chunk: int | None = None, devices=None, n_points: int | None = None):
        import jax

        self.cfg = cfg
        self.devices = tuple(jax.local_devices() if devices is None else devices)
        nd = len(self.devices)
        if chunk is None:
            chunk = GPU_CHUNK if _on_gpu(self.devices) else CPU_CHUNK
        want = max(1, min(chunk, n_points if n_points is not None else chunk))
        self.width = -(-want // nd) * nd            # want rounded up to a multiple of nd
        self.solver_cfg, self.slots = solver_settings(cfg, self.devices, self.width // nd)

    def describe(self) -> dict:
        """What solved the sweep's points (results.json's ``solver``): the settings, the batch
        width, the queue's slots per device and the devices."""
        return {"back_end": "jax", "execution": "batch", "solver_config": dataclasses.asdict(self.solver_cfg),
                "batch": self.width, "slots": self.slots, "devices": [str(d) for d in self.devices]}

    def solve_many(self, scns, variant, on_result=None) -> list[Plan]:
        from jaxgrasp.planning import batch

        opts = sweep_options(self.cfg, variant)
        out = []
        for i in range(0, len(scns), self.width):
            part = list(scns[i:i + self.width])
            n_real = len(part)
            part += [part[-1]] * (self.width - n_real)
            t0 = time.perf_counter()
            sols = batch.solve_ocp_many(part, opts, self.solver_cfg, devices=self.devices,   # any mix of path shapes
                                          slots=self.slots)
            dt = (time.perf_counter() - t0) / n_real
            for one in sols[:n_real]:
                out.append(one.to_plan(solve_time_s=dt))
                if on_result is not None:
                    on_result(out[-1].converged)
        return out


def execution_mode(cfg: SweepConfig, devices=None) -> str:
    """'single' or 'batch': the JAX back end's execution for this sweep on these devices."""
    if cfg.execution != "auto":
        return cfg.execution
    import jax

    devs = tuple(jax.local_devices() if devices is None else devices)
    return "single" if all(d.platform == "cpu" for d in devs) and len(devs) == 1 else "batch"


def make_backend(cfg: SweepConfig, devices=None, n_points: int | None = None):
    """The back end of ``cfg.solver`` (and, for JAX, of its execution on ``devices``)."""
    if cfg.solver == "casadi":
        return _CasadiBackend(cfg)
    if execution_mode(cfg, devices) == "single":
        return _JaxSingleBackend(cfg)
    return _JaxBackend(cfg, devices=devices, n_points=n_points)


def min_feasible_mu(backend, scn: Scenario, variant: str, lo: float, hi: float, tol: float = 1e-3) -> float | None:
    """Smallest feasible mu between an infeasible ``lo`` and a feasible ``hi``, to ``tol``.

    Bisection for a one-at-a-time backend; a backend with a batch ``width`` k > 1 tests k
    evenly spaced values per round (k-section: the bracket shrinks k + 1 times per round).
    """
    k = max(1, int(getattr(backend, "width", 1)))

    def feasible(mus):
        res = backend.solve_many([scn.replace(mu=float(m)) for m in mus], variant)
        return [_status(r) == "converged" for r in res]

    if not feasible([hi])[0]:
        return None
    if feasible([lo])[0]:
        return lo
    while hi - lo > tol:
        print(f"jaxgrasp.studies.sweep.run: minimal mu of {scn.name} ({variant}) in [{lo:.4f}, {hi:.4f}]", file=sys.stderr,
              flush=True)
        mids = [lo + (hi - lo) * (i + 1) / (k + 1) for i in range(k)]
        ok = feasible(mids)
        first = next((i for i, f in enumerate(ok) if f), None)
        # feasibility is monotone in mu: the bracket is [last infeasible, first feasible]
        if first is None:
            lo = mids[-1]
        else:
            hi = mids[first]
            lo = mids[first - 1] if first > 0 else lo
    return hi


def _status(result) -> str:
    """The status of a back end's result: a :class:`Plan`'s, or the first item of a
    (status, ...) tuple (the light feasibility doubles of the tests)."""
    return result.status if isinstance(result, Plan) else result[0]

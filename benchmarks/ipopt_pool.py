"""IPOPT on every core: P processes, each solving its share of the problems one after another,
as a user with a P-core host (and jaxipm's comparison) would run the reference.

Each worker process (spawned, its JAX on the CPU, BLAS and OpenMP at one thread) builds its
NLPs, waits at a barrier with the others, then solves its problems; the pool's rate is the
problems over the wall time from the barrier to the last worker's end (the builds excluded,
as :func:`jaxgrasp.reference.mu_sweep` excludes its one build). Problems are named, not sent:
("bundled", scenario name, mu) or ("generated", seed, half, path index, paths, mu), each
rebuilt in the worker (no scenario crosses a pipe).
"""

from __future__ import annotations

import collections
import multiprocessing as mp
import os
import time

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "JAX_PLATFORMS": "cpu",
              "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}
"""The workers' environment: one core each, and never the GPU (16 processes would each take it)."""


def _scenario(spec: tuple):
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import bundled_path, load_scenario

    if spec[0] == "bundled":
        return arms.resolve_ik(load_scenario(bundled_path(spec[1]))).replace(mu=float(spec[2]))
    from jaxgrasp.model import generate

    _, seed, half, i, _k, mu = spec
    return generate.random_scenario(seed, 2 * i + {"report": 1, "tuning": 0}[half]).replace(mu=float(mu))


def _worker(specs: list[tuple], opts: tuple, barrier, results) -> None:
    """Build this worker's NLPs (one per path), wait for the others, solve each problem."""
    from jaxgrasp import reference

    variant, formulation, N, points = opts
    t0 = time.perf_counter()
    scns = [_scenario(s) for s in specs]
    built: dict = {}
    for s, scn in zip(specs, scns):
        key = s[:2] if s[0] == "bundled" else s[:4]
        if key not in built:
            built[key] = reference.build_casadi_ocp(scn, variant, formulation, N, points)
    build_s = time.perf_counter() - t0
    barrier.wait()
    start = time.time()
    rows = []
    for s, scn in zip(specs, scns):
        key = s[:2] if s[0] == "bundled" else s[:4]
        sol = reference.solve_casadi(scn, variant, formulation, N, points, built=built[key])
        rows.append({"status": sol.status, "iterations": int(sol.iterations), "solve_time_s": float(sol.solve_time_s),
                     "objective": float(sol.objective), "t_e": float(sol.t_e)})
    results.put({"pid": os.getpid(), "start": start, "end": time.time(), "build_s": build_s, "rows": rows})


def ipopt_processes(specs: list[tuple], opts: tuple, processes: int) -> dict:
    """IPOPT on ``specs`` in ``processes`` worker processes (problem i to worker i mod P);
    ``opts`` = (variant, formulation, N, constraint points)."""
    processes = max(1, min(processes, len(specs)))
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(processes), ctx.Queue()
    saved = {k: os.environ.get(k) for k in ONE_THREAD}
    os.environ.update(ONE_THREAD)            # the spawned workers' environment
    try:
        workers = [ctx.Process(target=_worker, args=(specs[i::processes], opts, barrier, results))
                   for i in range(processes)]
        for w in workers:
            w.start()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    got = [results.get() for _ in workers]
    for w in workers:
        w.join()
    wall = max(g["end"] for g in got) - min(g["start"] for g in got)
    rows = [r for g in got for r in g["rows"]]
    return {"processes": processes, "problems": len(rows), "formulation": opts[1], "wall_s": wall,
                "solves_per_s": len(rows) / wall, "build_s_max": max(g["build_s"] for g in got),
                "per_process_solves_per_s": [len(g["rows"]) / (g["end"] - g["start"]) for g in got],
                "statuses": dict(collections.Counter(r["status"] for r in rows)),
                "mean_iterations": sum(r["iterations"] for r in rows) / len(rows),
                "sum_solve_time_s": sum(r["solve_time_s"] for r in rows), "cpus": os.cpu_count(),
                "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None}


def mu_specs(scenario: str, mus) -> list[tuple]:
    """The mu batch's problems: the bundled ``scenario`` at each mu."""
    return [("bundled", scenario, float(m)) for m in mus]


def held_out_specs(k_paths: int, seed: int, half: str, mus) -> list[tuple]:
    """The held-out batch's first problems: path i mod K of the generator's ``half`` at mu i."""
    return [("generated", seed, half, i % k_paths, k_paths, float(m)) for i, m in enumerate(mus)]

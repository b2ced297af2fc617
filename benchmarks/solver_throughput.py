"""Batched throughput of the JAX solver on whatever device JAX finds (CPU here, GPU there).

    python benchmarks/solver_throughput.py [--scenario 3D1] [--variant const] [--N 20]
        [--points 1] [--batches 64,1024,4096] [--mu 0.4:0.7] [--ipopt K] [--devices D]
        [--cfg "model_passes=1;linear_solver=cyclic-unrolled"] [--ipopt-processes [P]]
        [--ipopt-per-process M] [--out FILE.json]

B problems that differ in mu (evenly spaced in the --mu range) are solved by one vmapped,
jit-compiled call (:func:`jaxgrasp.planning.batch.solve_ocp_batch`); ``compile_s`` (a first call
with the limits at one step, :func:`warm_up_config`: the compile, the set-up and one step)
and the run time of the second, full call are reported with solves/s and the count of each
status. ``--devices D`` (D >= 1) splits each batch over the first D local
devices instead (:func:`jaxgrasp.planning.batch.solve_ocp_sharded`, ``shard_map``), and reports
the allocator's peak memory of each of them: run it with D = 1, 2, 4, 8 for a scaling study
on a multi-GPU host.

``--paths random:K [--seed S] [--half report|tuning]``: instead of one path, a held-out batch
from the scenario generator (:mod:`jaxgrasp.model.generate`, its report half: odd indices; the
tuning half, even indices, for choosing settings): K random 3D/6D paths
with random mass, mu, COM and pad offsets; a batch of B problems takes path i mod K with mu
drawn uniformly in the --mu range (seeded). Paths of different shapes are solved together
(:func:`jaxgrasp.planning.batch.solve_ocp_many`: a set-up program per shape, one batch of the
solver program). With ``--ipopt K2`` IPOPT solves the first K2 problems of the batch
one after another (a new NLP per path; solve time only, as for the mu batch).

``--ipopt K`` (K > 0, and only if ``casadi`` imports): before the JAX batches, K problems
with mu evenly spaced in the same range, same scenario, variant, N and constraint points
(the reduced formulation, as the JAX batch), are solved by IPOPT looped on this machine's
CPU exactly as ``benchmarks/solver_vs_casadi.py``'s batch comparison does
(:func:`jaxgrasp.reference.mu_sweep`: one NLP built, then re-solved for each mu; wall time
of the loop, build excluded). The
result goes to the JSON's ``"ipopt"`` entry and every JAX row gets ``ipopt_solves_per_s``
and ``ratio_vs_ipopt`` = JAX-batch solves/s / IPOPT-looped solves/s, both measured on the
same host. Without casadi the rows say ``"ipopt": null`` and the reason.

``--ipopt-processes [P]`` (P: every core of this host when left out; needs ``--ipopt`` or sets
it to 8): IPOPT also in P processes at once, each solving M = ``--ipopt-per-process`` problems
of the same kind one after another (one NLP built per process and path, builds excluded;
``benchmarks/ipopt_pool.py``): what a user with P cores runs, and what jaxipm compares with.
The JSON's ``"ipopt_processes"`` holds that pool's rate and every row gets
``ratio_vs_ipopt_processes`` beside ``ratio_vs_ipopt`` (one core); ``machine`` names the
devices (``jax_device_kinds``: the GPU's model).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import jaxgrasp  # noqa: F401  (float64)
import jax
import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.planning import batch, planner
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.nlp import Status


def cpu_model() -> str:
    try:
        return next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def machine() -> dict:
    return {"platform": platform.platform(), "cpu_model": cpu_model(), "cpus": os.cpu_count(), "jax": jax.__version__,
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()],
            "jax_device_kinds": [d.device_kind for d in jax.devices()]}


def ipopt_looped(scn, opts: OCPOptions, mus) -> dict:
    """IPOPT looped over the problems of ``mus`` on this CPU (:func:`jaxgrasp.reference.mu_sweep`:
    one NLP built, cold starts; build time excluded from the loop's)."""
    from jaxgrasp import reference as casadi_ref# needs casadi; imported only when asked for

    sw = casadi_ref.mu_sweep(scn, mus, opts.variant, opts.formulation, opts.N, opts.constraint_points)
    rows = sw["rows"]
    K = len(rows)
    return dict(problems=K, formulation=opts.formulation, build_s=sw["build_time_s"], loop_s=sw["total_time_s"],
                solves_per_s=K / sw["total_time_s"], statuses=dict(collections.Counter(r["status"] for r in rows)),
                mean_iterations=float(np.mean([r["iterations"] for r in rows])),
                sum_solve_time_s=float(sum(r["solve_time_s"] for r in rows)),
                mu=[float(mus[0]), float(mus[-1])],
                t_e_converged=[float(r["t_e"]) for r in rows if r["status"] == "converged"][:: max(1, K // 8)])


def _finish_row(row: dict, devs, ipopt: dict | None, rows: list, on_row, ipopt_par: dict | None = None) -> None:
    """Add the devices' peak memory (the JAX allocator's, None on a CPU) and the ratios to
    IPOPT (looped on one core; in P processes), print the row and keep it."""
    peaks = [(d.memory_stats() or {}).get("peak_bytes_in_use") for d in devs]
    if all(pk is not None for pk in peaks):
        row["device_peak_bytes_in_use"] = int(peaks[0])
        row["peak_bytes_per_device"] = [int(pk) for pk in peaks]
        row["peak_bytes_per_problem"] = int(peaks[0]) / row["batch"]
    if ipopt:
        row.update(ipopt_solves_per_s=ipopt["solves_per_s"], ratio_vs_ipopt=row["solves_per_s"] / ipopt["solves_per_s"])
    if ipopt_par:
        row.update(ipopt_processes=ipopt_par["processes"], ipopt_processes_solves_per_s=ipopt_par["solves_per_s"],
                   ratio_vs_ipopt_processes=row["solves_per_s"] / ipopt_par["solves_per_s"])
    print(json.dumps(row), flush=True)
    rows.append(row)
    if on_row is not None:
        on_row(rows)


def _cfg_text(cfg: planner.SolverConfig) -> str:
    """The fields of ``cfg`` that differ from the defaults, as --cfg would give them."""
    base = planner.SolverConfig()
    return ",".join(f"{f.name}={getattr(cfg, f.name)}" for f in dataclasses.fields(cfg)
                    if getattr(cfg, f.name) != getattr(base, f.name))


def warm_up_config(cfg: planner.SolverConfig) -> planner.SolverConfig:
    """``cfg`` stopped after one Newton step of one outer iteration per phase: the same compiled
    program (the limits are traced), so the untimed first call compiles it without solving
    the batch a second time (a long held-out batch did not fit a device call twice)."""
    return dataclasses.replace(cfg, max_outer=1, max_inner=1)


def held_out(K: int, seed: int, half: str = "report") -> list:
    """K scenarios of the generator's report half (odd indices) of stream ``seed``, or of its
    tuning half (even indices) for choosing settings."""
    from jaxgrasp.model import generate

    first = {"report": 1, "tuning": 0}[half]
    return [generate.random_scenario(seed, 2 * i + first) for i in range(K)]


def held_out_batch(paths: list, B: int, mu_lo: float, mu_hi: float, seed: int) -> list:
    """B problems: path i mod K of ``paths`` with mu uniform in [mu_lo, mu_hi] (seeded)."""
    mus = np.random.default_rng([seed, B]).uniform(mu_lo, mu_hi, B)
    return [paths[i % len(paths)].replace(mu=mus[i]) for i in range(B)]


def ipopt_each(scns: list, opts: OCPOptions) -> dict:
    """IPOPT on each problem of ``scns`` (a new NLP each; solve time only)."""
    from jaxgrasp import reference as casadi_ref

    rows = [casadi_ref.solve_casadi(s, opts.variant, opts.formulation, opts.N, opts.constraint_points) for s in scns]
    t = sum(r.solve_time_s for r in rows)
    return dict(problems=len(rows), formulation=opts.formulation, build_s=sum(r.build_time_s for r in rows),
                loop_s=t, solves_per_s=len(rows) / t, statuses=dict(collections.Counter(r.status for r in rows)),
                mean_iterations=float(np.mean([r.iterations for r in rows])), sum_solve_time_s=t,
                objectives=[float(r.objective) for r in rows])


def run_held_out(paths: list, variant: str, N: int, points: int, batches, mu_lo: float, mu_hi: float, seed: int,
                 on_row=None, ipopt: dict | None = None, devices: int = 0,
                 cfg: planner.SolverConfig = planner.SolverConfig(), slots: int = 0, each: bool = False,
                 ipopt_par: dict | None = None) -> list[dict]:
    opts = OCPOptions(variant=variant, N=N, constraint_points=points)
    devs = jax.devices()[:devices] if devices > 0 else jax.devices()[:1]
    slots = slots or None
    rows = []
    for B in batches:
        scns = held_out_batch(paths, B, mu_lo, mu_hi, seed)
        t0 = time.perf_counter()
        if each:  # single solves, one thread per core (the CPU sweep's default): compile on one problem per shape
            first = list({s.unlabelled().shape_key(): s for s in scns}.values())
            batch.solve_each(first, opts, warm_up_config(cfg))
        else:
            batch.solve_ocp_many(scns, opts, warm_up_config(cfg), devices=devs, slots=slots)
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        if each:
            progress = lambda i, sol, sec: (i + 1) % 256 == 0 and print(  # noqa: E731
                json.dumps({"solved": i + 1, "of": B, "elapsed_s": round(time.perf_counter() - t0, 1)}), flush=True)
            sols = batch.solve_each(scns, opts, cfg, on_result=progress)
        else:
            sols = batch.solve_ocp_many(scns, opts, cfg, devices=devs, slots=slots)
        t_run = time.perf_counter() - t0
        status = np.array([int(x.status) for x in sols])
        st = collections.Counter(Status(int(c)).label for c in status)
        failed = [dict(path=scns[i].name, mu=float(scns[i].mu), status=Status(int(status[i])).label)
                  for i in np.flatnonzero(status != Status.CONVERGED)]
        row = dict(source=f"random:{len(paths)} seed={seed}", cfg=_cfg_text(cfg), linear_solver=cfg.linear_solver, slots=slots,
                   form="single solves (batch.solve_each)" if each else ("queue" if slots else "lockstep"), shapes=len({x.n_ctrl for x in paths}), variant=variant,
                   N=N, points=points, batch=B, devices=len(devs), compile_s=t_first, run_s=t_run,
                   solves_per_s=B / t_run, statuses=dict(st), not_converged=failed[:50],
                   mean_outer=float(np.mean([int(x.outer_iterations) for x in sols])),
                   mean_inner=float(np.mean([int(x.inner_iterations) for x in sols])),
                   max_inner=int(np.max([int(x.inner_iterations) for x in sols])),
                   pbm_share=float(np.mean([bool(x.pbm) for x in sols])))
        if ipopt and "objectives" in ipopt:
            k = len(ipopt["objectives"])
            jo = np.array([float(x.objective) for x in sols[:k]])
            row["objective_rel_diff_vs_ipopt_max"] = float(np.nanmax(np.abs(jo / np.array(ipopt["objectives"]) - 1)))
        _finish_row(row, devs, ipopt, rows, on_row, ipopt_par)
    return rows


def run(scenario: str, variant: str, N: int, points: int, batches, mu_lo: float, mu_hi: float,
        on_row=None, ipopt: dict | None = None, devices: int = 0,
        cfg: planner.SolverConfig = planner.SolverConfig(), slots: int = 0, ipopt_par: dict | None = None) -> list[dict]:
    slots = slots or None
    scn = arms.resolve_ik(load_scenario(bundled_path(scenario)))
    opts = OCPOptions(variant=variant, N=N, constraint_points=points)
    if devices > len(jax.devices()):
        raise SystemExit(f"--devices {devices}: only {len(jax.devices())} local devices")
    devs = jax.devices()[:devices] if devices > 0 else jax.devices()[:1]
    if devices > 0:
        solve = lambda scns, c=cfg: batch.solve_ocp_sharded(scns, opts, c, devices=devs, slots=slots)  # noqa: E731
    else:
        solve = lambda scns, c=cfg: batch.solve_ocp_batch(scns, opts, c, slots=slots)  # noqa: E731
    rows = []
    for B in batches:
        mus = np.linspace(mu_lo, mu_hi, B)
        scns = batch.broadcast_scenario(scn, B, mu=mus)
        t0 = time.perf_counter()
        jax.block_until_ready(solve(scns, warm_up_config(cfg)))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve(scns))
        t_run = time.perf_counter() - t0
        st = collections.Counter(Status(int(c)).label for c in np.asarray(sol.status))
        conv = np.asarray(sol.status) == Status.CONVERGED
        row = dict(scenario=scenario, variant=variant, N=N, points=points, batch=B, cfg=_cfg_text(cfg), linear_solver=cfg.linear_solver,
                   slots=slots,
                   devices=len(devs), sharded=devices > 0,
                   compile_s=t_first, run_s=t_run, solves_per_s=B / t_run,
                   statuses=dict(st), mean_outer=float(np.mean(np.asarray(sol.outer_iterations))),
                   mean_inner=float(np.mean(np.asarray(sol.inner_iterations))),
                   t_e_converged=[float(x) for x in np.asarray(sol.t_e)[conv][:: max(1, conv.sum() // 8)]])
        _finish_row(row, devs, ipopt, rows, on_row, ipopt_par)
    return rows


def host_cores() -> int:
    """The cores this process may run on (the affinity mask's, else the host's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _ipopt_processes(a, paths: list, batches: list[int], lo: float, hi: float) -> dict:
    """IPOPT in P processes (:mod:`ipopt_pool`) on P * M problems of the batch's kind: the mu
    batch's scenario at mu evenly spaced in the range, or the held-out batch's first problems."""
    import ipopt_pool

    P = a.ipopt_processes or host_cores()
    K = P * a.ipopt_per_process
    if paths:
        mus = np.random.default_rng([a.seed, max(batches)]).uniform(lo, hi, max(max(batches), K))[:K]
        specs = ipopt_pool.held_out_specs(len(paths), a.seed, a.half, mus)   # held_out_batch's first K
    else:
        specs = ipopt_pool.mu_specs(a.scenario, np.linspace(lo, hi, K))
    return ipopt_pool.ipopt_processes(specs, (a.variant, "reduced", a.N, a.points), P)


def _ipopt_baselines(a, paths: list, batches: list[int], lo: float, hi: float) -> tuple:
    """(IPOPT looped on one core, a note, IPOPT in P processes or None), as the flags ask."""
    ipopt, ipopt_note = None, "not asked for (--ipopt 0)"
    if a.ipopt_processes is not None and a.ipopt == 0:
        a.ipopt = 8          # the one-core baseline beside the processes'
    if a.ipopt > 0:
        try:
            import casadi
            ipopt_note = f"casadi {casadi.__version__}, IPOPT looped on this host's CPU"
        except ImportError as e:
            ipopt_note = f"casadi does not import here: {e}"
        else:
            opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
            if paths:
                ipopt = ipopt_each(held_out_batch(paths, max(batches), lo, hi, a.seed)[:a.ipopt], opts)
            else:
                ipopt = ipopt_looped(arms.resolve_ik(load_scenario(bundled_path(a.scenario))), opts, np.linspace(lo, hi, a.ipopt))
            print(json.dumps({"ipopt": ipopt}), flush=True)
    ipopt_par = None
    if ipopt is not None and a.ipopt_processes is not None:
        ipopt_par = _ipopt_processes(a, paths, batches, lo, hi)
        print(json.dumps({"ipopt_processes": ipopt_par}), flush=True)
    return ipopt, ipopt_note, ipopt_par


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", default="const")
    ap.add_argument("--N", type=int, default=20)
    ap.add_argument("--points", type=int, default=1)
    ap.add_argument("--batches", default="64,1024,4096")
    ap.add_argument("--mu", default="0.4:0.7")
    ap.add_argument("--ipopt", type=int, default=0, metavar="K",
                    help="also solve K problems with IPOPT looped on this CPU (needs casadi); 0: skip")
    ap.add_argument("--devices", type=int, default=0, metavar="D",
                    help="split each batch over the first D local devices (shard_map); 0: vmap on one device")
    ap.add_argument("--paths", default="", metavar="random:K",
                    help="a held-out batch of K random paths from the generator instead of --scenario")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--half", choices=("report", "tuning"), default="report",
                    help="which half of the generator --paths draws from (tuning: for choosing settings)")
    ap.add_argument("--cfg", default="", help="SolverConfig overrides, e.g. model_passes=1; several sets "
                    "separated by ';' are each run on the same batches (one IPOPT measurement for all)")
    ap.add_argument("--linear-solver", choices=("sequential", "cyclic", "cyclic-unrolled"), default="sequential",
                    help="the Newton system's block-tridiagonal solve (SolverConfig.linear_solver)")
    ap.add_argument("--slots", type=int, default=0, metavar="S",
                    help="solve S problems at a time, finished ones making way for waiting ones "
                         "(jaxgrasp.nlp.compact); 0: the whole batch in lockstep")
    ap.add_argument("--each", action="store_true",
                    help="with --paths: solve the problems one by one, a thread per core (jaxgrasp.planning.batch.solve_each), "
                         "instead of as one batch")
    ap.add_argument("--ipopt-processes", type=int, nargs="?", const=0, default=None, metavar="P",
                    help="also IPOPT in P processes, each looping over its share (as jaxipm compares; "
                         "default P: every core of this host), and the ratio to it; needs casadi")
    ap.add_argument("--ipopt-per-process", type=int, default=2, metavar="M",
                    help="problems per IPOPT process with --ipopt-processes (default 2)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_throughput.json"))
    a = ap.parse_args(argv)
    lo, hi = (float(v) for v in a.mu.split(":"))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    batches = [int(b) for b in a.batches.split(",")]
    paths = []
    if a.each and not a.paths:
        raise SystemExit("--each: only with --paths (the mu batch's single solves are benchmarks/end_to_end.py's)")
    if a.paths:
        kind, _, k = a.paths.partition(":")
        if kind != "random" or not k.isdigit() or int(k) < 1:
            raise SystemExit(f"--paths {a.paths!r}: expected random:K with K >= 1")
        t0 = time.perf_counter()
        paths = held_out(int(k), a.seed, a.half)
        print(json.dumps({"generated_paths": len(paths), "seconds": time.perf_counter() - t0,
                          "control_points": sorted({p.n_ctrl for p in paths})}), flush=True)
    ipopt, ipopt_note, ipopt_par = _ipopt_baselines(a, paths, batches, lo, hi)

    def save(rows):  # after every batch: a run stopped by a time limit keeps what it measured
        a.out.write_text(json.dumps({"machine": machine(), "ipopt": ipopt, "ipopt_note": ipopt_note,
                                     "ipopt_processes": ipopt_par, "rows": rows}, indent=1))

    save([])
    rows: list = []
    for text in a.cfg.split(";"):
        cfg = planner.SolverConfig.from_overrides(text, planner.SolverConfig(linear_solver=a.linear_solver))
        done = list(rows)
        keep = lambda new, done=done: save(done + new)  # noqa: E731
        if paths:
            rows = done + run_held_out(paths, a.variant, a.N, a.points, batches, lo, hi, a.seed, on_row=keep,
                                       ipopt=ipopt, devices=a.devices, cfg=cfg, slots=a.slots, each=a.each,
                                       ipopt_par=ipopt_par)
        else:
            rows = done + run(a.scenario, a.variant, a.N, a.points, batches, lo, hi, on_row=keep, ipopt=ipopt,
                              devices=a.devices, cfg=cfg, slots=a.slots, ipopt_par=ipopt_par)
        save(rows)
    print("written", a.out)


if __name__ == "__main__":
    main()

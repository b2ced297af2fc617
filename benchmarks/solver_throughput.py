"""Batched throughput of the JAX solver on whatever device JAX finds (CPU here, GPU there).

    python benchmarks/solver_throughput.py [--scenario 3D1] [--variant const] [--N 20]
        [--points 1] [--batches 64,1024,4096] [--mu 0.4:0.7] [--ipopt K] [--devices D]
        [--out FILE.json]

B problems that differ in mu (evenly spaced in the --mu range) are solved by one vmapped,
jit-compiled call (:func:`jaxgrasp.planner.solve_ocp_batch`); compile time (first call
minus a second call) and the run time of the second call are reported with solves/s and
the count of each status. ``--devices D`` (D >= 1) splits each batch over the first D local
devices instead (:func:`jaxgrasp.planner.solve_ocp_sharded`, ``shard_map``), and reports
the allocator's peak memory of each of them: run it with D = 1, 2, 4, 8 for a scaling study
on a multi-GPU host.

``--ipopt K`` (K > 0, and only if ``casadi`` imports): before the JAX batches, K problems
with mu evenly spaced in the same range, same scenario, variant, N and constraint points
(the reduced formulation, as the JAX batch), are solved by IPOPT looped on this machine's
CPU exactly as ``benchmarks/solver_vs_casadi.py``'s batch comparison does
(:func:`jaxgrasp.casadi_ref.mu_sweep`: one NLP built, then re-solved for each mu; wall time
of the loop, build excluded). The
result goes to the JSON's ``"ipopt"`` entry and every JAX row gets ``ipopt_solves_per_s``
and ``ratio_vs_ipopt`` = JAX-batch solves/s / IPOPT-looped solves/s, both measured on the
same host. Without casadi the rows say ``"ipopt": null`` and the reason.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import time
from pathlib import Path

import jaxgrasp  # noqa: F401  (float64)
import jax
import numpy as np

from jaxgrasp import arms, planner
from jaxgrasp.problem import OCPOptions
from jaxgrasp.scenario import bundled_path, load_scenario
from jaxgrasp.solver import Status


def cpu_model() -> str:
    try:
        return next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def machine() -> dict:
    return {"platform": platform.platform(), "cpu_model": cpu_model(), "cpus": os.cpu_count(), "jax": jax.__version__,
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()]}


def ipopt_looped(scn, opts: OCPOptions, mus) -> dict:
    """IPOPT looped over the problems of ``mus`` on this CPU (:func:`jaxgrasp.casadi_ref.mu_sweep`:
    one NLP built, cold starts; build time excluded from the loop's)."""
    from jaxgrasp import casadi_ref  # needs casadi; imported only when asked for

    sw = casadi_ref.mu_sweep(scn, mus, opts.variant, opts.formulation, opts.N, opts.constraint_points)
    rows = sw["rows"]
    K = len(rows)
    return dict(problems=K, formulation=opts.formulation, build_s=sw["build_time_s"], loop_s=sw["total_time_s"],
                solves_per_s=K / sw["total_time_s"], statuses=dict(collections.Counter(r["status"] for r in rows)),
                mean_iterations=float(np.mean([r["iterations"] for r in rows])),
                sum_solve_time_s=float(sum(r["solve_time_s"] for r in rows)),
                mu=[float(mus[0]), float(mus[-1])],
                t_e_converged=[float(r["t_e"]) for r in rows if r["status"] == "converged"][:: max(1, K // 8)])


def run(scenario: str, variant: str, N: int, points: int, batches, mu_lo: float, mu_hi: float,
        on_row=None, ipopt: dict | None = None, devices: int = 0) -> list[dict]:
    scn = arms.resolve_ik(load_scenario(bundled_path(scenario)))
    opts = OCPOptions(variant=variant, N=N, constraint_points=points)
    if devices > len(jax.devices()):
        raise SystemExit(f"--devices {devices}: only {len(jax.devices())} local devices")
    devs = jax.devices()[:devices] if devices > 0 else jax.devices()[:1]
    if devices > 0:
        solve = lambda scns: planner.solve_ocp_sharded(scns, opts, devices=devs)  # noqa: E731
    else:
        solve = lambda scns: planner.solve_ocp_batch(scns, opts)  # noqa: E731
    rows = []
    for B in batches:
        mus = np.linspace(mu_lo, mu_hi, B)
        scns = planner.broadcast_scenario(scn, B, mu=mus)
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve(scns))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve(scns))
        t_run = time.perf_counter() - t0
        st = collections.Counter(Status(int(c)).label for c in np.asarray(sol.status))
        conv = np.asarray(sol.status) == Status.CONVERGED
        row = dict(scenario=scenario, variant=variant, N=N, points=points, batch=B,
                   devices=len(devs), sharded=devices > 0,
                   compile_s=max(t_first - t_run, 0.0), run_s=t_run, solves_per_s=B / t_run,
                   statuses=dict(st), mean_outer=float(np.mean(np.asarray(sol.outer_iterations))),
                   mean_inner=float(np.mean(np.asarray(sol.inner_iterations))),
                   t_e_converged=[float(x) for x in np.asarray(sol.t_e)[conv][:: max(1, conv.sum() // 8)]])
        peaks = [(d.memory_stats() or {}).get("peak_bytes_in_use") for d in devs]  # None on CPU
        if all(pk is not None for pk in peaks):  # the JAX allocator's peak so far in this process
            row["device_peak_bytes_in_use"] = int(peaks[0])
            row["peak_bytes_per_device"] = [int(pk) for pk in peaks]
        if ipopt:
            row.update(ipopt_solves_per_s=ipopt["solves_per_s"],
                       ratio_vs_ipopt=row["solves_per_s"] / ipopt["solves_per_s"])
        print(json.dumps(row), flush=True)
        rows.append(row)
        if on_row is not None:
            on_row(rows)
    return rows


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
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_throughput.json"))
    a = ap.parse_args(argv)
    lo, hi = (float(v) for v in a.mu.split(":"))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    ipopt, ipopt_note = None, "not asked for (--ipopt 0)"
    if a.ipopt > 0:
        try:
            import casadi
            ipopt_note = f"casadi {casadi.__version__}, IPOPT looped on this host's CPU"
        except ImportError as e:
            ipopt_note = f"casadi does not import here: {e}"
        else:
            scn = arms.resolve_ik(load_scenario(bundled_path(a.scenario)))
            opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
            ipopt = ipopt_looped(scn, opts, np.linspace(lo, hi, a.ipopt))
            print(json.dumps({"ipopt": ipopt}), flush=True)

    def save(rows):  # after every batch: a run stopped by a time limit keeps what it measured
        a.out.write_text(json.dumps({"machine": machine(), "ipopt": ipopt, "ipopt_note": ipopt_note,
                                     "rows": rows}, indent=1))

    save([])
    save(run(a.scenario, a.variant, a.N, a.points, [int(b) for b in a.batches.split(",")], lo, hi,
             on_row=save, ipopt=ipopt, devices=a.devices))
    print("written", a.out)


if __name__ == "__main__":
    main()

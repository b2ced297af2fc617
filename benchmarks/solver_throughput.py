"""Batched throughput of the JAX solver on whatever device JAX finds (CPU here, GPU there).

    python benchmarks/solver_throughput.py [--scenario 3D1] [--variant const] [--N 20]
        [--points 1] [--batches 64,1024,4096] [--mu 0.4:0.7] [--out FILE.json]

B problems that differ in mu (evenly spaced in the --mu range) are solved by one vmapped,
jit-compiled call (:func:`jaxgrasp.planner.solve_ocp_batch`); compile time (first call
minus a second call) and the run time of the second call are reported with solves/s and
the count of each status. IPOPT is not run here (the CasADi wheel need not exist on the
GPU host): compare with the looped-IPOPT rate of ``benchmarks/solver_vs_casadi.py``
measured on the same CPU, and say which machine gave which number.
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

from jaxgrasp import planner
from jaxgrasp.problem import OCPOptions
from jaxgrasp.scenario import bundled_path, load_scenario
from jaxgrasp.solver import Status


def machine() -> dict:
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()]}


def run(scenario: str, variant: str, N: int, points: int, batches, mu_lo: float, mu_hi: float,
        on_row=None) -> list[dict]:
    scn = load_scenario(bundled_path(scenario))
    opts = OCPOptions(variant=variant, N=N, constraint_points=points)
    rows = []
    for B in batches:
        mus = np.linspace(mu_lo, mu_hi, B)
        scns = planner.broadcast_scenario(scn, B, mu=mus)
        t0 = time.perf_counter()
        sol = jax.block_until_ready(planner.solve_ocp_batch(scns, opts))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        sol = jax.block_until_ready(planner.solve_ocp_batch(scns, opts))
        t_run = time.perf_counter() - t0
        st = collections.Counter(Status(int(c)).label for c in np.asarray(sol.status))
        conv = np.asarray(sol.status) == Status.CONVERGED
        row = dict(scenario=scenario, variant=variant, N=N, points=points, batch=B,
                   compile_s=max(t_first - t_run, 0.0), run_s=t_run, solves_per_s=B / t_run,
                   statuses=dict(st), mean_outer=float(np.mean(np.asarray(sol.outer_iterations))),
                   mean_inner=float(np.mean(np.asarray(sol.inner_iterations))),
                   t_e_converged=[float(x) for x in np.asarray(sol.t_e)[conv][:: max(1, conv.sum() // 8)]])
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
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_throughput.json"))
    a = ap.parse_args(argv)
    lo, hi = (float(v) for v in a.mu.split(":"))
    a.out.parent.mkdir(parents=True, exist_ok=True)

    def save(rows):  # after every batch: a run stopped by a time limit keeps what it measured
        a.out.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=1))

    save(run(a.scenario, a.variant, a.N, a.points, [int(b) for b in a.batches.split(",")], lo, hi, on_row=save))
    print("written", a.out)


if __name__ == "__main__":
    main()

"""The JAX augmented-Lagrangian solver against the CasADi + IPOPT reference, side by side.

    python benchmarks/solver_vs_casadi.py [--scenarios 3D1,3D2,6D1,6D2] [--variants const,vary]
        [--formulations reduced,full] [--N 100] [--points 4] [--repeats 3] [--batch 64]
        [--out benchmarks/results/solver_vs_casadi.json]

For each case both solvers solve the same OCP (same N, same constraint points). Reported:
t_e, objective, f_p(0)/max/mean, iterations, the median wall time of ``--repeats`` solves
of each (JAX compile time separately; the solvers alternate, JAX then IPOPT, so that a slow
spell of the machine falls on both), the fine-grid worst violation, and ratio = jax / ipopt
time.
With ``--batch B`` it also times B problems that differ in mu: one vmapped JAX call
against IPOPT looped over the same problems (one NLP built, re-solved), and reports the
throughput of each. Results go to ``--out`` as {"machine": ..., "rows": [...],
"batch": [...]} and a markdown table beside it (same name, .md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import numpy as np

from jaxgrasp import reference as casadi_ref
from jaxgrasp.model import arms
from jaxgrasp.planning import batch, planner
from jaxgrasp.planning import compiled
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.ocp.verify import verify_plan


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()],
            "load_average": os.getloadavg()}


def one_case(scn, opts: OCPOptions, repeats: int) -> dict:
    # compile, and one untimed warm-up solve
    sol, t_compile, _ = planner.timed_solve(scn, opts, repeats=1)
    built = casadi_ref.build_casadi_ocp(scn, opts.variant, opts.formulation, opts.N, opts.constraint_points)
    # the two solvers alternate (JAX, IPOPT, JAX, IPOPT, ...): a slow spell of a shared
    # machine then lands on both sides of the ratio instead of on one
    t_j, t_i, cs = [], [], None
    for _ in range(repeats):
        sol, _, t = planner.timed_solve(scn, opts, repeats=1)
        t_j.append(t)
        cs = casadi_ref.solve_casadi(scn, opts.variant, opts.formulation, opts.N, opts.constraint_points, built=built)
        t_i.append(cs.solve_time_s)
    vj = verify_plan(scn, opts, sol.t_e, sol.x, sol.u, sol.objective)
    vc = verify_plan(scn, opts, cs.t_e, cs.x, cs.u, cs.objective)
    t_jax, t_ipopt = statistics.median(t_j), statistics.median(t_i)
    return {
        "scenario": scn.name, "variant": opts.variant, "formulation": opts.formulation, "N": opts.N,
        "constraint_points": opts.constraint_points,
        "jax_status": sol.status_enum.label, "ipopt_status": cs.status,
        "jax_t_e": float(sol.t_e), "ipopt_t_e": float(cs.t_e),
        "jax_objective": float(sol.objective), "ipopt_objective": float(cs.objective),
        "objective_rel_diff": float(sol.objective / cs.objective - 1.0),
        "jax_f_p0": vj.metrics["f_p0"], "ipopt_f_p0": vc.metrics["f_p0"],
        "jax_f_p_max": vj.metrics["f_p_max"], "ipopt_f_p_max": vc.metrics["f_p_max"],
        "jax_f_p_mean": vj.metrics["f_p_mean"], "ipopt_f_p_mean": vc.metrics["f_p_mean"],
        "jax_iterations": int(sol.inner_iterations), "jax_outer_iterations": int(sol.outer_iterations),
        "jax_phase": "pbm" if bool(sol.pbm) else "phr",
        "ipopt_iterations": int(cs.iterations),
        "jax_time_s": t_jax, "ipopt_time_s": t_ipopt, "ratio": t_jax / t_ipopt,
        "jax_times_s": t_j, "ipopt_times_s": t_i,
        "jax_compile_s": t_compile, "ipopt_build_s": float(cs.build_time_s),
        "jax_worst_violation": list(vj.worst()), "ipopt_worst_violation": list(vc.worst()),
    }


def batch_case(scn, opts: OCPOptions, B: int) -> dict:
    mus = np.linspace(0.4, 0.7, B)
    batch = batch.broadcast_scenario(scn, B, mu=mus)
    cfg = planner.SolverConfig()
    t0 = time.perf_counter()
    args = jax.block_until_ready(compiled.core_args(batch.unlabelled(), opts, cfg, True))   # set-up, compiled
    t_setup = time.perf_counter() - t0
    fn = compiled.core_fn(opts, compiled.cfg_key(cfg), True)
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    t_compile = time.perf_counter() - t0 + t_setup
    t0 = time.perf_counter()
    args = compiled.core_args(batch.unlabelled(), opts, cfg, True)
    sol = jax.block_until_ready(compiled(*args))
    t_jax = time.perf_counter() - t0
    sw = casadi_ref.mu_sweep(scn, mus, opts.variant, opts.formulation, opts.N, opts.constraint_points)
    t_ipopt = sw["total_time_s"]
    st = [r["status"] for r in sw["rows"]]
    return {"scenario": scn.name, "variant": opts.variant, "formulation": opts.formulation, "N": opts.N,
            "batch": B, "jax_compile_s": t_compile, "jax_time_s": t_jax, "ipopt_time_s": t_ipopt,
            "jax_solves_per_s": B / t_jax, "ipopt_solves_per_s": B / t_ipopt, "speedup": t_ipopt / t_jax,
            "jax_converged": int(np.sum(np.asarray(sol.status) == 0)),
            "ipopt_converged": sum(s == "converged" for s in st)}


def markdown(res: dict) -> str:
    lines = ["| scenario | variant | form | N | JAX status | IPOPT status | t_e JAX / IPOPT [s] | objective rel. diff |"
             " JAX time [s] | IPOPT time [s] | ratio | JAX compile [s] |", "|" + "---|" * 12]
    for r in res["rows"]:
        lines.append(f"| {r['scenario']} | {r['variant']} | {r['formulation']} | {r['N']} | {r['jax_status']} | "
                     f"{r['ipopt_status']} | {r['jax_t_e']:.4f} / {r['ipopt_t_e']:.4f} | {r['objective_rel_diff']:+.2e} | "
                     f"{r['jax_time_s']:.3f} | {r['ipopt_time_s']:.3f} | {r['ratio']:.3f} | {r['jax_compile_s']:.1f} |")
    if res.get("batch"):
        lines += ["", "| batch | scenario | variant | JAX solves/s | IPOPT solves/s | speed-up | converged JAX / IPOPT |",
                  "|---|---|---|---|---|---|---|"]
        for b in res["batch"]:
            lines.append(f"| {b['batch']} | {b['scenario']} | {b['variant']} | {b['jax_solves_per_s']:.2f} | "
                         f"{b['ipopt_solves_per_s']:.2f} | {b['speedup']:.2f} | {b['jax_converged']} / {b['ipopt_converged']} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--formulations", default="reduced,full")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=64, help="0 to skip the batched comparison")
    ap.add_argument("--single", type=int, default=1, help="0 to skip the single-solve rows (batch only)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_vs_casadi.json"))
    a = ap.parse_args(argv)
    res = {"machine": machine(), "rows": [], "batch": []}
    for name in a.scenarios.split(","):
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        for form in a.formulations.split(",") if a.single else ():
            for variant in a.variants.split(","):
                opts = OCPOptions(variant=variant, formulation=form, N=a.N, constraint_points=a.points)
                row = one_case(scn, opts, a.repeats)
                res["rows"].append(row)
                print(json.dumps(row), flush=True)
    if a.batch:
        scn = arms.resolve_ik(load_scenario(bundled_path(a.scenarios.split(",")[0])))
        for variant in a.variants.split(","):
            opts = OCPOptions(variant=variant, formulation="reduced", N=a.N, constraint_points=a.points)
            b = batch_case(scn, opts, a.batch)
            res["batch"].append(b)
            print(json.dumps(b), flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    a.out.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()

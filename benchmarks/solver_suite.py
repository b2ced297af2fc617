"""The JAX solver against IPOPT on a held-out suite of random scenarios, side by side.

    python -m benchmarks.solver_suite [--half tuning|report|both] [--n 24] [--seed 2026]
        [--variants const,vary] [--N 100] [--points 4] [--repeats 3] [--only 0,4]
        [--formulation reduced|full] [--bundled] [--no-ipopt] [--cfg reg_update=nielsen]
        [--out benchmarks/results/solver_suite.json]

Problems: scenarios 0..n-1 of :func:`jaxgrasp.model.generate.random_scenarios` (seed ``--seed``;
kinds perturbed / new3d / new6d in turn), each in both variants, the reduced form (or
``--formulation full``), N nodes,
``--points`` constraint points per interval. The split is fixed by the scenario index:
even = tuning half, odd = report half (:func:`jaxgrasp.model.generate.split_half`), both
variants of a scenario in the same half. ``--bundled`` runs the four bundled scenarios
instead (the campaign cases).

Per problem: one untimed JAX solve after the compile, then ``--repeats`` alternating solves
(JAX, IPOPT, JAX, ...) so a slow spell of the shared machine falls on both; the medians
give the ratio JAX / IPOPT. Reported per row: seed, index, kind, variant, JAX status and
phase (PBM or the PHR fallback), Newton steps, outer iterations, IPOPT iterations, times,
ratio, objective relative difference; per half: converged count, fast-phase share, median
and max ratio. Results go to ``--out`` (JSON, with machine, commit and date) and a
markdown table beside it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
from pathlib import Path

import jax
import numpy as np

from jaxgrasp import reference as casadi_ref
from jaxgrasp.model import arms, generate
from jaxgrasp.planning import planner
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario
from jaxgrasp.nlp import SolverConfig

ROOT = Path(__file__).resolve().parent.parent


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()],
            "load_average": os.getloadavg()}


def commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"],
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def problems(a) -> list[tuple[int, str, str, object]]:
    """(index, kind, half, scenario) of the selected problems' scenarios."""
    if a.bundled:
        return [(i, "bundled", "campaign", arms.resolve_ik(load_scenario(bundled_path(n)))) for i, n in enumerate(BUNDLED)]
    idx = range(a.n) if a.only is None else [int(x) for x in a.only.split(",")]
    out = []
    for i in idx:
        half = generate.split_half(i)
        if a.half != "both" and half != a.half:
            continue
        kind = generate.KINDS[i % len(generate.KINDS)]
        out.append((i, kind, half, generate.random_scenario(a.seed, i)))
    return out


def one_problem(scn, opts: OCPOptions, cfg: SolverConfig, repeats: int, ipopt: bool) -> dict:
    js = generate.canonical(scn)   # one compiled program per shape, whatever the name
    sol, t_compile, _ = planner.timed_solve(js, opts, cfg, repeats=1)
    built = (casadi_ref.build_casadi_ocp(scn, opts.variant, opts.formulation, opts.N, opts.constraint_points)
             if ipopt else None)
    t_j, t_i, cs = [], [], None
    for _ in range(repeats):
        sol, _, t = planner.timed_solve(js, opts, cfg, repeats=1)
        t_j.append(t)
        if ipopt:
            cs = casadi_ref.solve_casadi(scn, opts.variant, opts.formulation, opts.N, opts.constraint_points,
                                         built=built)
            t_i.append(cs.solve_time_s)
    row = {
        "variant": opts.variant, "N": opts.N, "constraint_points": opts.constraint_points,
        "jax_status": sol.status_enum.label, "jax_phase": "pbm" if bool(sol.pbm) else "phr",
        "jax_iterations": int(sol.inner_iterations), "jax_outer_iterations": int(sol.outer_iterations),
        "jax_t_e": float(sol.t_e), "jax_objective": float(sol.objective),
        "jax_time_s": statistics.median(t_j), "jax_times_s": t_j, "jax_compile_s": t_compile,
        "mass": float(scn.mass), "mu": float(scn.mu), "com_offset": np.asarray(scn.com_offset).tolist(),
        "pad_offset": float(scn.pad_offset),
    }
    if ipopt:
        row.update({
            "ipopt_status": cs.status, "ipopt_iterations": int(cs.iterations), "ipopt_t_e": float(cs.t_e),
            "ipopt_objective": float(cs.objective), "ipopt_time_s": statistics.median(t_i),
            "ipopt_times_s": t_i, "ratio": statistics.median(t_j) / statistics.median(t_i),
            "objective_rel_diff": float(sol.objective / cs.objective - 1.0),
        })
    return row


def summary(rows: list[dict]) -> list[dict]:
    out = []
    for half in sorted({r["half"] for r in rows}):
        rs = [r for r in rows if r["half"] == half]
        ratios = [r["ratio"] for r in rs if "ratio" in r]
        out.append({
            "half": half, "problems": len(rs),
            "converged": sum(r["jax_status"] == "converged" for r in rs),
            "fast_phase": sum(r["jax_phase"] == "pbm" for r in rs),
            "fast_phase_share": sum(r["jax_phase"] == "pbm" for r in rs) / len(rs),
            "newton_steps_median": statistics.median(r["jax_iterations"] for r in rs),
            "newton_steps_max": max(r["jax_iterations"] for r in rs),
            "median_ratio": statistics.median(ratios) if ratios else None,
            "max_ratio": max(ratios) if ratios else None,
            "above_1x": sum(x > 1.0 for x in ratios),
            "max_abs_objective_rel_diff": max((abs(r["objective_rel_diff"]) for r in rs if "ratio" in r),
                                              default=None),
        })
    return out


def markdown(res: dict) -> str:
    f = lambda x, fmt: "-" if x is None else format(x, fmt)  # noqa: E731
    lines = [f"Solver suite: commit {res['commit']}, {res['date']}, {res['machine']['platform']}, "
             f"{res['machine']['cpus']} CPUs, JAX {res['machine']['jax_backend']}; "
             f"seed {res['seed']}, N = {res['N']}, {res['constraint_points']} constraint points, "
             f"{res.get('formulation', 'reduced')} form, cfg '{res.get('cfg', '')}', "
             f"{res['repeats']} alternating repeats (medians).", "",
             "| half | problems | converged | fast phase | Newton steps median / max | median ratio | max ratio | > 1x |"
             " max abs obj. rel. diff |", "|" + "---|" * 9]
    for s in res["summary"]:
        lines.append(f"| {s['half']} | {s['problems']} | {s['converged']} | {s['fast_phase']} "
                     f"({100 * s['fast_phase_share']:.0f} %) | {s['newton_steps_median']:g} / {s['newton_steps_max']} | "
                     f"{f(s['median_ratio'], '.3f')} | {f(s['max_ratio'], '.3f')} | {s['above_1x']} | "
                     f"{f(s['max_abs_objective_rel_diff'], '.1e')} |")
    lines += ["", "| half | index | kind | variant | mu | mass | JAX status | phase | Newton steps (outer) |"
              " IPOPT iter. | JAX [s] | IPOPT [s] | ratio | obj. rel. diff |", "|" + "---|" * 14]
    for r in res["rows"]:
        lines.append(f"| {r['half']} | {r['index']} | {r['kind']} | {r['variant']} | {r['mu']:.3f} | "
                     f"{r['mass']:.2f} | {r['jax_status']} | {r['jax_phase']} | {r['jax_iterations']} "
                     f"({r['jax_outer_iterations']}) | {r.get('ipopt_iterations', '-')} | {r['jax_time_s']:.3f} | "
                     f"{f(r.get('ipopt_time_s'), '.3f')} | {f(r.get('ratio'), '.3f')} | "
                     f"{f(r.get('objective_rel_diff'), '+.1e')} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--half", choices=("tuning", "report", "both"), default="both")
    ap.add_argument("--n", type=int, default=24, help="scenarios (each in both variants)")
    ap.add_argument("--seed", type=int, default=generate.DEFAULT_SEED)
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--formulation", choices=("reduced", "full"), default="reduced")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", default=None, help="comma-separated scenario indices")
    ap.add_argument("--bundled", action="store_true", help="the four bundled scenarios instead")
    ap.add_argument("--no-ipopt", dest="ipopt", action="store_false", help="JAX only (diagnosis)")
    ap.add_argument("--cfg", default="", help="SolverConfig overrides, e.g. pbm_rho0=100,pbm_z0=0.3")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/solver_suite.json"))
    a = ap.parse_args(argv)
    cfg = SolverConfig.from_overrides(a.cfg)
    res = {"machine": machine(), "commit": commit(),
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "seed": a.seed, "n": a.n, "N": a.N, "constraint_points": a.points, "repeats": a.repeats,
           "cfg": a.cfg, "formulation": a.formulation, "rows": []}
    for i, kind, half, scn in problems(a):
        for variant in a.variants.split(","):
            opts = OCPOptions(variant=variant, formulation=a.formulation, N=a.N, constraint_points=a.points)
            row = {"seed": a.seed, "index": i, "name": scn.name, "kind": kind, "half": half,
                   **one_problem(scn, opts, cfg, a.repeats, a.ipopt)}
            res["rows"].append(row)
            print(json.dumps({k: v for k, v in row.items() if not k.endswith("times_s")}), flush=True)
    res["summary"] = summary(res["rows"])
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    a.out.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()

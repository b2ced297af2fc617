"""The SOCP bound (jaxgrasp.bound) against one IPOPT solve of the campaign OCP, same run.

    python benchmarks/bound.py [--scenarios 3D1,3D2,6D1,6D2] [--grids 200,500,1000]
        [--N 100] [--points 4] [--repeats 3] [--jax] [--out benchmarks/results/bound.json]

Per scenario and grid size: the model evaluation on the grid (one jitted call, compile
excluded), the minimum-time SOCP alone (median of ``--repeats`` clarabel solves) and the
whole bound of each variant (t_e and J: a branch and bound over f_p for const, two SOCPs
for vary), with the t_e and J bounds. Per campaign case (scenario x variant, at the default
grid): one IPOPT solve of the N-interval OCP (the campaign's settings; ``--jax`` adds one
warm JAX solve, its compile excluded and reported apart) and the relative gaps
(t_e* - t_bound) / t_bound and (J* - J_bound) / J_bound. Results go to ``--out`` as
{"machine", "commit", "grid_rows", "cases"} and a markdown table beside it (.md). The
warm-start study (the bound's profile as the solver's initial guess) is
``benchmarks/warm_start.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

from jaxgrasp import bound, reference as casadi_ref
from jaxgrasp.runtime.provenance import provenance
from jaxgrasp.model.scenario import load_scenario


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "load_average": os.getloadavg()}


def grid_row(scn, n: int, repeats: int) -> dict:
    bound.make_grid(scn, n)                                  # compile (or cache load) apart
    t0 = time.perf_counter()
    g = bound.make_grid(scn, n)
    t_feat = time.perf_counter() - t0
    times, sol = [], None
    for _ in range(repeats):
        sol, *_ = bound.min_time(scn, g, "vary")
        times.append(sol.time_s)
    row = {"scenario": scn.name, "grid": n, "features_s": t_feat, "socp_min_time_s": statistics.median(times),
           "socp_status": sol.status}
    for v in ("const", "vary"):
        t0 = time.perf_counter()
        r = bound.bound(scn, v, g)
        row[v] = {"t_e": r.t_e, "objective": r.objective, "n_solves": r.n_solves, "clarabel_s": r.solve_time_s,
                  "wall_s": time.perf_counter() - t0}
    return row


def case_row(scn, variant: str, res: bound.BoundResult, N: int, points: int, with_jax: bool) -> dict:
    built = casadi_ref.build_casadi_ocp(scn, variant, "reduced", N, points)
    cs = casadi_ref.solve_casadi(scn, variant, "reduced", N, points, built=built)
    row = {"scenario": scn.name, "variant": variant, "N": N, "constraint_points": points,
           "grid": res.grid, "t_bound": res.t_e, "J_bound": res.objective, "bound_wall_clarabel_s": res.solve_time_s,
           "bound_n_solves": res.n_solves, "ipopt_status": cs.status, "ipopt_t_e": cs.t_e,
           "ipopt_objective": cs.objective, "ipopt_solve_s": cs.solve_time_s, "ipopt_build_s": cs.build_time_s,
           "gap_t_e": (cs.t_e - res.t_e) / res.t_e, "gap_J": (cs.objective - res.objective) / res.objective,
           "binding": {k: round(sum(hi - lo for lo, hi in v), 4) for k, v in res.binding.items()}}
    if with_jax:
        from jaxgrasp.planning import planner
        from jaxgrasp.ocp.problem import OCPOptions

        opts = OCPOptions(variant=variant, N=N, constraint_points=points)
        sol, t_compile, _ = planner.timed_solve(scn, opts, repeats=1)
        sol, _, t = planner.timed_solve(scn, opts, repeats=1)
        row.update(jax_t_e=float(sol.t_e), jax_solve_s=t, jax_compile_s=t_compile)
    return row


def markdown(out: dict) -> str:
    m = out["machine"]
    lines = [f"# SOCP bound vs IPOPT ({out['date']}, commit {out['commit']})", "",
             f"Machine: {m['platform']}, {m['cpus']} CPUs, load average at start {m['load_average']}. "
             "`python benchmarks/bound.py` " + " ".join(out["argv"]), "",
             "## SOCP time per grid size", "",
             ("| scenario | grid | features [s] | min-time SOCP [s] | t_e bound [s] | bound const: J, solves, clarabel [s] "
             "| bound vary: J, solves, clarabel [s] |"), "|---|---|---|---|---|---|---|"]
    for r in out["grid_rows"]:
        c, v = r["const"], r["vary"]
        lines.append(f"| {r['scenario']} | {r['grid']} | {r['features_s']:.3f} | {r['socp_min_time_s']:.3f} | "
                     f"{c['t_e']:.5f} | {c['objective']:.2f}, {c['n_solves']}, {c['clarabel_s']:.2f} | "
                     f"{v['objective']:.2f}, {v['n_solves']}, {v['clarabel_s']:.2f} |")
    lines += ["", "## Campaign plans against their bounds (IPOPT, same run)", "",
              ("| scenario | variant | IPOPT status | t_e* [s] | t_e bound [s] | gap t_e | J* | J bound | gap J "
              "| IPOPT solve [s] | bound clarabel [s] |"), "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in out["cases"]:
        lines.append(f"| {r['scenario']} | {r['variant']} | {r['ipopt_status']} | {r['ipopt_t_e']:.4f} | "
                     f"{r['t_bound']:.4f} | {100 * r['gap_t_e']:.1f} % | {r['ipopt_objective']:.2f} | "
                     f"{r['J_bound']:.2f} | {100 * r['gap_J']:.1f} % | {r['ipopt_solve_s']:.3f} | "
                     f"{r['bound_wall_clarabel_s']:.3f} |")
    lines += ["", ("t_e bound: minimum time with the jerk limits dropped (no weights); J bound: k2 u'u dropped, "
              "const by branch and bound over f_p, vary by the McCormick envelope of f_p dt (looser). "
              "The gap is the price of the jerk limits plus, for J, the looseness of the relaxation."), ""]
    jax_rows = [r for r in out["cases"] if "jax_solve_s" in r]
    if jax_rows:
        lines += ["## The bound against one solve of each solver (same run)", "",
                  "| scenario | variant | bound (SOCPs, clarabel) [s] | IPOPT solve [s] | JAX solve [s] (compile [s]) "
                  "| JAX t_e* [s] |", "|---|---|---|---|---|---|"]
        for r in jax_rows:
            lines.append(f"| {r['scenario']} | {r['variant']} | {r['bound_wall_clarabel_s']:.3f} | "
                         f"{r['ipopt_solve_s']:.3f} | {r['jax_solve_s']:.3f} ({r['jax_compile_s']:.1f}) | "
                         f"{r['jax_t_e']:.4f} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2")
    ap.add_argument("--grids", default="200,500,1000")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jax", action="store_true", help="also one warm JAX solve per case (compiles!)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/bound.json"))
    args = ap.parse_args()
    import sys

    out = {"machine": machine(), "commit": provenance().get("git_commit"), "date": time.strftime("%Y-%m-%d"),
           "argv": sys.argv[1:], "grid_rows": [], "cases": []}
    for name in args.scenarios.split(","):
        scn = load_scenario(name)
        for n in (int(x) for x in args.grids.split(",")):
            out["grid_rows"].append(grid_row(scn, n, args.repeats))
            print(json.dumps(out["grid_rows"][-1]), flush=True)
        g = bound.make_grid(scn, bound.DEFAULT_GRID)
        for v in ("const", "vary"):
            out["cases"].append(case_row(scn, v, bound.bound(scn, v, g), args.N, args.points, args.jax))
            print(json.dumps(out["cases"][-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    args.out.with_suffix(".md").write_text(markdown(out))


if __name__ == "__main__":
    main()

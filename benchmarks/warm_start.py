"""The warm start from the bound's profile (jaxgrasp.planning.warm_start) against the septic guess.

    python benchmarks/warm_start.py [--scenarios 3D1,3D2,6D1,6D2] [--variants const,vary]
        [--N 100] [--points 4] [--repeats 5] [--grid 200] [--duals] [--out benchmarks/results/warm_start.json]

For each campaign case (reduced form) the JAX solver starts once from each guess, the same
scaled NLP (the bound guess is scaled with the septic guess's scales). Reported: status,
Newton steps (``inner_iterations``: the load-independent measure), outer iterations, the
phase that produced the plan, the Newton steps from the plan's own optimum as the guess
(the limit of any primal warm start; with ``--duals`` also from its optimum and multipliers),
t_e and J of both and their relative difference (same optimum
or not), the guess's own t_e beside the bound's and the plan's, and the median solve time of
``--repeats`` runs of each, the two guesses alternating (septic, bound, septic, ...) so a
slow spell of the shared machine falls on both; ratio = bound / septic. The bound guess's
build (the bound's grid, its SOCPs, the jerk fit: host work before the solve) is timed
apart and given in a second ratio, (solve + build) / septic. Compiles are excluded (one
warm-up solve first). Results go to ``--out`` as {"machine", "commit", "date", "rows"} and
a markdown table beside it (.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms
from jaxgrasp.planning import planner, warm_start
from jaxgrasp.planning import compiled
from jaxgrasp.ocp import problem
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.nlp import SolverConfig, solve_nlp
from jaxgrasp.runtime.provenance import provenance
from jaxgrasp.model.scenario import load_scenario


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "jax_backend": jax.default_backend(), "load_average": os.getloadavg()}


@functools.lru_cache(maxsize=None)
def _dual_program(opts: OCPOptions):
    """The solver from given multipliers (solve_nlp's mult0, which the planner does not pass)."""
    nlp = problem.build_nlp(opts)
    fixed = jnp.asarray(problem.fixed_mask(opts))
    data = jnp.arange(opts.N + 1)
    return jax.jit(lambda w, p, prm, mult, cfg: solve_nlp(nlp, w, p, fixed, data, prm, cfg, mult0=mult))


def from_optimum_with_duals(scn, opts: OCPOptions, sol) -> int:
    """Newton steps from a plan's own optimum and multipliers, the PBM floor pbm_z0 on the
    inequality multipliers lowered to 1e-6 (else it resets the inactive rows' duals): the
    limit of a primal-dual warm start."""
    cfg = dataclasses.replace(SolverConfig(), second_order=False, pbm_z0=1e-6)
    w0, p0, prm, _, _ = compiled.core_args(scn.unlabelled(), opts, cfg, False)
    w, p = problem.scaled_guess(scn, opts, prm.scales, sol.t_e, sol.x, sol.u)
    res = _dual_program(opts)(w, p, problem.solver_params(prm, opts), sol.multipliers, cfg)
    return int(res.inner_iterations)


def one_case(scn, opts: OCPOptions, repeats: int, grid: int, duals: bool = False) -> dict:
    planner.timed_solve(scn, opts, repeats=1)                      # compile (or load), warm-up
    warm_start.bound_guess(scn, opts, grid)                        # the grid's feature program, warm-up
    t0 = time.perf_counter()
    g = warm_start.bound_guess(scn, opts, grid)
    t_build = time.perf_counter() - t0
    if g is None:
        raise RuntimeError(f"{scn.name}: the bound found no motion")
    t_s, t_b, sol_s, sol_b = [], [], None, None
    for _ in range(repeats):
        sol_s, _, t = planner.timed_solve(scn, opts, repeats=1)
        t_s.append(t)
        sol_b, _, t = planner.timed_solve(scn, opts, repeats=1, guess=g)
        t_b.append(t)
    ms, mb = statistics.median(t_s), statistics.median(t_b)
    # the limit of any primal warm start: the septic plan's own optimum as the guess
    best = warm_start.InitialGuess(t_e=float(sol_s.t_e), x=np.asarray(sol_s.x), u=np.asarray(sol_s.u),
                                   t_bound=g.t_bound, width=0.0, stretch=0.0)
    sol_o = planner.solve_ocp(scn, opts, guess=best)
    extra = {"optimum_dual_newton": from_optimum_with_duals(scn, opts, sol_s)} if duals else {}
    return {
        **extra,
        "scenario": scn.name, "variant": opts.variant, "N": opts.N, "constraint_points": opts.constraint_points,
        "grid": grid,
        "septic_status": sol_s.status_enum.label, "bound_status": sol_b.status_enum.label,
        "septic_newton": int(sol_s.inner_iterations), "bound_newton": int(sol_b.inner_iterations),
        "optimum_newton": int(sol_o.inner_iterations), "optimum_status": sol_o.status_enum.label,
        "septic_outer": int(sol_s.outer_iterations), "bound_outer": int(sol_b.outer_iterations),
        "septic_phase": "pbm" if bool(sol_s.pbm) else "phr", "bound_phase": "pbm" if bool(sol_b.pbm) else "phr",
        "septic_t_e": float(sol_s.t_e), "bound_t_e": float(sol_b.t_e),
        "septic_objective": float(sol_s.objective), "bound_objective": float(sol_b.objective),
        "objective_rel_diff": float(sol_b.objective / sol_s.objective - 1.0),
        "guess_t_e": g.t_e, "guess_t_bound": g.t_bound, "guess_filter_width_s": g.width, "guess_stretch": g.stretch,
        "guess_f_p0": float(g.x[0, 1]),
        "septic_time_s": ms, "bound_time_s": mb, "septic_times_s": t_s, "bound_times_s": t_b,
        "build_s": t_build, "ratio": mb / ms, "ratio_with_build": (mb + t_build) / ms,
    }


def markdown(out: dict) -> str:
    m = out["machine"]
    lines = [f"# Warm start from the bound vs the septic guess ({out['date']}, commit {out['commit']})", "",
             f"Machine: {m['platform']}, {m['cpus']} CPUs, JAX {m['jax_backend']}, load average at start "
             f"{tuple(round(x, 2) for x in m['load_average'])}. `python benchmarks/warm_start.py` " + " ".join(out["argv"]),
             "", ("| scenario | variant | status septic / bound | Newton steps septic / bound (from the optimum; with its multipliers) | outer | J rel. diff "
                  "| t_e* [s] | guess t_e [s] (bound) | solve septic [s] | solve bound [s] | ratio | build [s] "
                  "| ratio with build |"), "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {r['septic_status']} / {r['bound_status']} | "
            f"{r['septic_newton']} / {r['bound_newton']} ({r['optimum_newton']}"
            f"{'; ' + str(r['optimum_dual_newton']) if 'optimum_dual_newton' in r else ''}) | {r['septic_outer']} / {r['bound_outer']} | "
            f"{r['objective_rel_diff']:+.1e} | {r['septic_t_e']:.4f} | {r['guess_t_e']:.3f} ({r['guess_t_bound']:.3f}) | "
            f"{r['septic_time_s']:.3f} | {r['bound_time_s']:.3f} | {r['ratio']:.2f} | {r['build_s']:.2f} | "
            f"{r['ratio_with_build']:.2f} |")
    rows = out["rows"]
    if rows:
        ns, nb = sum(r["septic_newton"] for r in rows), sum(r["bound_newton"] for r in rows)
        ts, tb = sum(r["septic_time_s"] for r in rows), sum(r["bound_time_s"] for r in rows)
        tbb = tb + sum(r["build_s"] for r in rows)
        lines += ["", f"All {len(rows)} cases: Newton steps {ns} septic, {nb} bound ({nb / ns:.2f}); solve time "
                      f"{ts:.2f} s septic, {tb:.2f} s bound ({tb / ts:.2f}), {tbb:.2f} s with the guess's build "
                      f"({tbb / ts:.2f})."]
    if rows:
        same = max(abs(r["objective_rel_diff"]) for r in rows)
        no = sum(r["optimum_newton"] for r in rows)
        conv = all(r["septic_status"] == r["bound_status"] == "converged" for r in rows)
        faster = tbb < ts and nb < ns
        lines += ["", "## Decision", "",
                  f"Same optima: {'yes' if conv and same < 1e-6 else 'no'} (all converged: {conv}; largest |J rel. diff| "
                  f"{same:.1e}). Faster, counting the guess's build: {'yes' if faster else 'no'} ({tbb / ts:.2f} of the "
                  f"septic's time; {tb / ts:.2f} without the build, {nb / ns:.2f} of its Newton steps). The default "
                  f"therefore {'becomes the bound guess' if faster and conv and same < 1e-6 else 'stays the septic guess'}; "
                  "the bound guess is an option: `planner.solve_ocp(scn, opts, guess=\"bound\")` (or an "
                  "`InitialGuess` of `jaxgrasp.planning.warm_start.bound_guess`).", "",
                  (f"Why it saves so little: started from the plan's own optimum the solver takes {no} Newton steps "
                  f"({no / ns:.2f} of the septic's), so at N = {rows[0]['N']} no primal guess can save more; the step "
                  "count is set by the multiplier and penalty schedule (the PBM phase starts every inequality "
                  "multiplier at pbm_z0 and the penalty at pbm_rho0 whatever the point, then walks down its inner "
                  "tolerances), not by the distance to the optimum.") if conv and same < 1e-6 else
                  (f"The two guesses end in different local optima of this transcription (largest |J rel. diff| "
                   f"{same:.1e}; the bound guess's J is the "
                   f"{'higher' if sum(r['objective_rel_diff'] for r in rows) > 0 else 'lower'}): its Newton steps "
                   "lead to another point, so they do not measure a warm start of the same solve.")]
        if all("optimum_dual_newton" in r for r in rows):
            nd = sum(r["optimum_dual_newton"] for r in rows)
            lines += ["", f"With the plan's multipliers as well (second number in brackets; pbm_z0 lowered to 1e-6 so "
                          f"that the PBM phase keeps them) the solver takes {nd} Newton steps ({nd / ns:.2f} of the "
                          "septic's): a primal-dual warm start close to the solution is what saves steps, e.g. from a "
                          "neighbouring solved problem of a sweep; the SOCP gives a primal profile only a jerk-free "
                          "relaxation away, and duals of other rows."]
    lines += ["", "Newton steps: the solver's inner iterations over all phases (independent of the machine's load); "
              "in brackets the steps from the septic plan's own optimum as the primal guess, the limit of any primal "
              "warm start (the multipliers start as they always do). "
              "Times: median of the repeats, set-up and solver programs (compiles excluded); the septic guess is "
              "computed inside the set-up program, the bound guess on the host before it (build column: the "
              "bound's grid, its feasibility and minimum-time SOCPs and the jerk fit).", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grid", type=int, default=warm_start.GUESS_GRID)
    ap.add_argument("--duals", action="store_true",
                    help="also the steps from the plan's optimum and multipliers (compiles one more program per variant)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/warm_start.json"))
    args = ap.parse_args()
    out = {"machine": machine(), "commit": provenance().get("git_commit"), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "argv": sys.argv[1:], "rows": []}
    for name in args.scenarios.split(","):
        scn = arms.resolve_ik(load_scenario(name))
        for v in args.variants.split(","):
            opts = OCPOptions(variant=v, N=args.N, constraint_points=args.points)
            out["rows"].append(one_case(scn, opts, args.repeats, args.grid, args.duals))
            print(json.dumps(out["rows"][-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    args.out.with_suffix(".md").write_text(markdown(out))


if __name__ == "__main__":
    main()

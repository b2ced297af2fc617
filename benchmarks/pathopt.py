"""Path optimisation on 3D1 and 6D1: t_e* before and after, the optimised path re-solved
by the CasADi reference from scratch, and the optimised plan rolled out in the MuJoCo cell.

    python benchmarks/pathopt.py [--scenarios 3D1,6D1] [--variant const] [--N 100] [--points 4]
        [--steps 20] [--compare-steps 8] [--compare-N 40] [--no-rollout] [--out benchmarks/results/pathopt]

For each scenario:

1. "optimiser": L-BFGS (capped steps, Armijo backtracking) against Adam at lr = 5 mm and 1 mm for
   ``--compare-steps`` accepted steps at N = ``--compare-N``: t_e* reached and solves spent;
2. the path optimisation itself (:func:`jaxgrasp.studies.pathopt.optimise`, L-BFGS) at N, points;
3. the start and the optimised scenario planned from scratch by the JAX solver and by IPOPT
   (``backends.plan_jax`` / ``plan_casadi``, N, points; fine-grid check): their t_e* must agree
   within 0.1 %;
4. the JAX plans of both rolled out in the C MuJoCo cell at the scenario's mu (the campaign's
   rollout: 3 s squeeze-up, 0.5 s hold after): held = not dropped and no slip start.

Writes ``OUT.json`` (everything, the histories included), ``OUT.md`` and the optimised scenarios
and plots beside them (``OUT-NAME-opt.toml``, ``OUT-NAME.png``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import jaxgrasp  # noqa: F401  (x64)
from jaxgrasp.model import arms
from jaxgrasp.studies import pathopt
from jaxgrasp.runtime import provenance
from jaxgrasp.model.generate import write_scenario
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import bundled_path, load_scenario


def _plan_both(scn, opts):
    from jaxgrasp.planning.backends import plan_casadi, plan_jax

    out = {}
    for name, fn in (("jax", plan_jax), ("ipopt", plan_casadi)):
        t0 = time.perf_counter()
        plan, ver = fn(scn, opts)
        out[name] = {"plan": plan, "t_e": float(plan.t_e), "objective": float(plan.objective),
                     "status": plan.status, "within": bool(ver.within()), "wall_s": time.perf_counter() - t0}
    out["rel_diff"] = (out["jax"]["t_e"] - out["ipopt"]["t_e"]) / out["ipopt"]["t_e"]
    return out


def _rollout(scn, plan):
    from jaxgrasp import sim

    t0 = time.perf_counter()
    res = sim.rollout(scn, plan, cfg=sim.RolloutConfig(t_squeeze=3.0, t_after=0.5))
    m = {k: (v if isinstance(v, (bool, int, str)) or v is None else float(v)) for k, v in dict(res.metrics).items()
         if np.ndim(v) == 0}
    m["held"] = bool(not m["dropped"] and m["slip_started_s"] is None)
    m["wall_s"] = time.perf_counter() - t0
    return m


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="3D1,6D1")
    ap.add_argument("--variant", default="const", choices=("const", "vary"))
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--compare-steps", type=int, default=8)
    ap.add_argument("--compare-N", type=int, default=40)
    ap.add_argument("--no-rollout", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/pathopt"))
    ap.add_argument("--report-only", action="store_true", help="re-make OUT.md and the plots from OUT.json")
    a = ap.parse_args(argv)
    if a.report_only:
        return report(json.loads(a.out.with_suffix(".json").read_text()), a.out)
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    rows = {}
    for name in a.scenarios.split(","):
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        row = {"scenario": name}
        # 1. the optimiser's choice, at a smaller N
        cmp_opts = OCPOptions(variant=a.variant, N=a.compare_N, constraint_points=2)
        row["optimiser"] = {}
        for which, lr in (("lbfgs", 5e-3), ("adam", 5e-3), ("adam", 1e-3)):
            t0 = time.perf_counter()
            res = pathopt.optimise(scn, cmp_opts, pathopt.PathOptConfig(steps=a.compare_steps, optimiser=which,
                                                                        lr=lr), log=log)
            row["optimiser"][f"{which} lr={lr:g}"] = {"t_e_start": res.t_e_start, "t_e_best": res.t_e_best,
                                       "solves": len(res.history), "stop": res.stop,
                                       "wall_s": time.perf_counter() - t0}
        # 2. the optimisation at N
        opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
        config = pathopt.PathOptConfig(steps=a.steps)
        t0 = time.perf_counter()
        res = pathopt.optimise(scn, opts, config, log=log)
        row["pathopt"] = {**pathopt.history_record(res, opts, config), "wall_s": time.perf_counter() - t0}
        row["pathopt"].pop("provenance")
        best = dataclasses.replace(res.scenario, name=f"{name}-opt")
        toml = write_scenario(best, a.out.with_name(f"{a.out.name}-{name}-opt.toml"))
        pathopt.plot(scn, best, res.history, a.out.with_name(f"{a.out.name}-{name}.png"))
        # 3. both paths planned from scratch by JAX and IPOPT
        fresh = arms.resolve_ik(load_scenario(toml))
        row["before"] = _plan_both(scn, opts)
        row["after"] = _plan_both(fresh, opts)
        # 4. the rollouts
        if not a.no_rollout:
            for key, s in (("before", scn), ("after", fresh)):
                row[key]["rollout"] = _rollout(s, row[key]["jax"]["plan"])
        for key in ("before", "after"):
            for b in ("jax", "ipopt"):
                row[key][b].pop("plan")
        rows[name] = row
        log(json.dumps({k: row[k] for k in ("optimiser",)}, default=str))
    rec = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "command": "python benchmarks/pathopt.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": platform.processor() or platform.machine(), "provenance": provenance(),
           "settings": {k: getattr(a, k) for k in ("variant", "N", "points", "steps", "compare_steps", "compare_N",
                                                   "no_rollout")}, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(rec, indent=1, default=str))
    report(rec, a.out)


def report(rec: dict, out: Path) -> None:
    """``OUT.md`` and the plots ``OUT-NAME.png`` from the record (``--report-only`` re-makes them)."""
    a = argparse.Namespace(**rec["settings"])
    rows = rec["rows"]
    for name, r in rows.items():
        before = load_scenario(bundled_path(name))
        after = load_scenario(out.with_name(f"{out.name}-{name}-opt.toml"))
        pathopt.plot(before, after, r["pathopt"]["history"], out.with_name(f"{out.name}-{name}.png"))
    md = [f"# Path optimisation through the differentiable solve ({rec['date']})", "",
          f"`{rec['command']}` on a 2-core {rec['machine']} CPU (commit {rec['provenance'].get('git_commit', '?')}); "
          f"{a.variant}, reduced form, N = {a.N}, {a.points} constraint points per interval; L-BFGS (steps capped at "
          f"{pathopt.PathOptConfig.max_step} m/rad, Armijo backtracking) for {a.steps} steps at most; the interior "
          "control points of r(s) and theta(s) move, the end poses and end tangents stay. Each path is solved from the "
          "previous plan and from the set-up's guess (the lower objective kept). \"From scratch\": the start and the "
          "optimised scenario files planned anew by `backends.plan_jax` and `plan_casadi` (IPOPT, its own initial "
          "guess), fine-grid checked. Rollouts: C MuJoCo cell at the scenario's mu, 3 s squeeze-up, 0.5 s hold after; "
          "held = not dropped and no slip start (the campaign's rule). Plots: `pathopt-NAME.png`; optimised scenarios: "
          "`pathopt-NAME-opt.toml`.", "",
          "| scenario | t_e* start [s] | t_e* optimised [s] | change | steps / paths solved | stop | JAX / IPOPT from scratch, "
          "optimised [s] | rel. diff | held (before / after) | slip max [mm] (before / after) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        po, af, bf = r["pathopt"], r["after"], r["before"]
        acc = sum(1 for h in po["history"] if h["accepted"]) - 1
        ro = ("| |" if a.no_rollout else f"{'yes' if bf['rollout']['held'] else 'NO'} / "
              f"{'yes' if af['rollout']['held'] else 'NO'} | {bf['rollout']['slip_max_mm']:.3f} / "
              f"{af['rollout']['slip_max_mm']:.3f}")
        md.append(f"| {name} | {bf['jax']['t_e']:.5f} | {af['jax']['t_e']:.5f} | "
                  f"{100 * (af['jax']['t_e'] - bf['jax']['t_e']) / bf['jax']['t_e']:+.2f} % | {acc} / "
                  f"{len(po['history'])} | {po['stop']} | {af['jax']['t_e']:.6f} / {af['ipopt']['t_e']:.6f} | "
                  f"{af['rel_diff']:+.1e} | {ro} |")
    md += ["", "Before the optimisation the start paths give JAX / IPOPT t_e* " + "; ".join(
        f"{n} {r['before']['jax']['t_e']:.6f} / {r['before']['ipopt']['t_e']:.6f}" for n, r in rows.items()) + ".",
           "", "## optimiser", "",
           f"The same runs at N = {a.compare_N}, 2 constraint points, {a.compare_steps} steps at most: t_e* reached and "
           "paths solved (a line-search trial is one). The wall time of each scenario's first row includes the "
           "compilation of the gradient program.", "",
           "| scenario | optimiser | t_e* start [s] | t_e* best [s] | change | paths solved | wall [s] | stop |",
           "|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        for which, o in r["optimiser"].items():
            md.append(f"| {name} | {which} | {o['t_e_start']:.5f} | {o['t_e_best']:.5f} | "
                      f"{100 * (o['t_e_best'] - o['t_e_start']) / o['t_e_start']:+.2f} % | {o['solves']} | "
                      f"{o['wall_s']:.1f} | {o['stop']} |")
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

"""What a user meets: the headline sweep and the main job, JAX against CasADi, cold and warm.

    python benchmarks/end_to_end.py [--jobs sweep,campaign,solve] [--runs jax-cold,jax-warm,casadi]
        [--cache DIR] [--repeats 5] [--out benchmarks/results/end_to_end]

Each command runs in a fresh process, as a user would type it, side by side in one run:

* ``python -m jaxgrasp.solve 3D1`` (job ``solve``) warm against ``--solver casadi``: both
  once to fill the cache, then ``--repeats`` times each, alternating, a fresh process each;
  the median wall and CPU (user + sys) seconds, and the ratio of the wall medians (target
  <= 0.3; the JAX run <= 3 s wall on a 2-core CPU);

* ``python -m jaxgrasp.sweep mu=0.4:0.6`` (84 points: 21 mu x the four bundled paths) on the
  JAX back end (the default) with an empty compile cache (cold) and again (warm), and the
  same command with ``solver=casadi``;
* the main job ``python -m jaxgrasp.campaign`` likewise (JAX cold, JAX warm) against
  ``--solver casadi``.

The CasADi commands run with a warm cache too (they use JAX for the fine-grid check), so
their time is their best. Reports wall times, the ratios (targets: sweep cold <= 0.35,
warm <= 0.15; main job cold <= 1, warm <= 0.3), and whether the JAX and CasADi results
agree (same statuses, objectives within 0.1 %). For the campaign it also records the phases
of every run (``timings.phases`` of its campaign.json: planning, figures, cross-check, rollouts,
report, each a wall-clock span) and the planning share, the JAX campaign's planning span over the
CasADi campaign's. ``--runs`` picks some of the three runs (``--cache``: a compile cache kept
from earlier runs, so ``--runs jax-warm`` alone is warm). Writes ``end_to_end.{json,md}``.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cache: Path, log: Path) -> tuple[float, int]:
    env = dict(os.environ, JAXGRASP_CACHE_DIR=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        p = subprocess.run(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT)
    dt = time.perf_counter() - t0
    print(f"  {dt:8.1f} s  rc {p.returncode}  {' '.join(cmd[2:])}", flush=True)
    return dt, p.returncode


def _run_timed(cmd: list[str], cache: Path, log: Path, tree: Path | None = None) -> tuple[float, float, int]:
    """(wall s, CPU s of the child: user + sys, exit code) of one fresh process (``tree``: the
    jaxgrasp source tree to run, first on PYTHONPATH)."""
    env = dict(os.environ, JAXGRASP_CACHE_DIR=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])
    with open(log, "w") as fh:
        t0 = time.perf_counter()
        # python -m puts the working folder first on sys.path: run in the tree itself
        p = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, cwd=tree or ROOT)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    rc = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    print(f"  {wall:8.2f} s wall  {cpu:6.2f} s cpu  rc {rc}  {' '.join(cmd[2:])}", flush=True)
    return wall, cpu, rc


def _solve_job(py: str, cache: Path, logs: Path, repeats: int, baseline: Path | None = None) -> dict:
    """Warm ``solve 3D1`` against ``--solver casadi``, alternating, ``repeats`` times each
    (``baseline``: another source tree's JAX run too, in the same alternation)."""
    cmds = {"jax": [py, "-m", "jaxgrasp.solve", "3D1"], "casadi": [py, "-m", "jaxgrasp.solve", "3D1", "--solver", "casadi"]}
    trees = {"jax": None, "casadi": None}
    if baseline is not None:
        cmds["baseline"], trees["baseline"] = cmds["jax"], baseline
    for name, cmd in cmds.items():      # fill the cache (the CasADi run's fine-grid check too)
        _run_timed(cmd, cache, logs / f"solve-{name}-fill.log", trees[name])
    runs: dict = {name: [] for name in cmds}
    for k in range(repeats):
        for name, cmd in cmds.items():
            runs[name].append(_run_timed(cmd, cache, logs / f"solve-{name}-{k}.log", trees[name]))
    med = {name: {"wall_s": statistics.median(r[0] for r in rs), "cpu_s": statistics.median(r[1] for r in rs)}
           for name, rs in runs.items()}
    out = {"jax_warm_s": med["jax"]["wall_s"], "casadi_s": med["casadi"]["wall_s"],
           "jax_warm_cpu_s": med["jax"]["cpu_s"], "casadi_cpu_s": med["casadi"]["cpu_s"],
           "ratio_warm": med["jax"]["wall_s"] / med["casadi"]["wall_s"],
           "runs": {name: [{"wall_s": w, "cpu_s": c, "rc": rc} for w, c, rc in rs] for name, rs in runs.items()},
           "command": " ".join(cmds["jax"][1:])}
    if baseline is not None:
        out.update(baseline_warm_s=med["baseline"]["wall_s"], baseline_warm_cpu_s=med["baseline"]["cpu_s"],
                   baseline_tree=baseline.name)
    print(f"  warm ratio {out['ratio_warm']:.3f} (JAX {out['jax_warm_s']:.2f} s, CasADi {out['casadi_s']:.2f} s)",
          flush=True)
    return out


def _sweep_rows(folder: Path) -> dict:
    with open(folder / "results.csv") as fh:
        return {(r["scenario"], r["variant"], round(float(r["mu"]), 6)): r for r in csv.DictReader(fh)}


def _compare_sweeps(a: Path, b: Path) -> dict:
    ra, rb = _sweep_rows(a), _sweep_rows(b)
    same_status = sum(ra[k]["status"] == rb[k]["status"] for k in ra)
    diffs = [abs(float(ra[k]["objective"]) - float(rb[k]["objective"])) / abs(float(rb[k]["objective"]))
             for k in ra if ra[k]["status"] == "converged" and rb[k]["status"] == "converged"]
    return {"points": len(ra), "same_status": same_status, "both_converged": len(diffs),
            "max_objective_rel_diff": max(diffs) if diffs else None}


def _compare_campaigns(a: Path, b: Path) -> dict:
    ja, jb = (json.loads((f / "campaign.json").read_text()) for f in (a, b))
    pa = {(p["scenario"], p["variant"]): p for p in ja["plans"]}
    pb = {(p["scenario"], p["variant"]): p for p in jb["plans"]}
    def objective(p):       # a plan row's objective: its fine-grid metrics (a row without: NaN)
        return float((p.get("metrics") or {}).get("objective", p.get("objective", float("nan"))))

    diffs = [abs(objective(pa[k]) - objective(pb[k])) / abs(objective(pb[k])) for k in pa if k in pb]
    return {"plans": len(pa), "same_status": sum(pa[k]["status"] == pb[k]["status"] for k in pa if k in pb),
            "max_objective_rel_diff": max(diffs) if diffs else None}


PHASES = ("planning", "figures", "crosscheck", "rollouts", "report")


def _phases(folder: Path) -> dict | None:
    """The phases of a campaign's run (campaign.json's ``timings.phases``; None if it has none)."""
    try:
        return json.loads((folder / "campaign.json").read_text())["timings"].get("phases")
    except (OSError, KeyError, ValueError):
        return None


def _phase_table(r: dict) -> list[str]:
    """The campaign runs' phases as spans (start-end, wall) and the warm planning share."""
    if not r.get("phases"):
        return []
    lines = ["", "Campaign phases, wall-clock spans from the run's start [s] (start-end: wall):", "",
             "| run | " + " | ".join(PHASES) + " |", "|---|" + "---|" * len(PHASES)]
    for tag, ph in r["phases"].items():
        cells = [(f"{ph[k]['start_s']:.1f}-{ph[k]['end_s']:.1f}: {ph[k]['wall_s']:.1f}" if ph and k in ph else "–")
                 for k in PHASES]
        lines.append(f"| {tag} | " + " | ".join(cells) + " |")
    if "planning_share_warm" in r:
        lines += ["", f"Planning share (warm JAX planning span / CasADi planning span): {r['planning_share_warm']:.3f}"]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", default="sweep,campaign,solve")
    ap.add_argument("--repeats", type=int, default=5, help="warm runs of each solve command (job solve)")
    ap.add_argument("--solve-baseline", type=Path,
                    help="job solve: also the warm JAX run of this jaxgrasp source tree (e.g. a git archive of an older commit)")
    ap.add_argument("--runs", default="jax-cold,jax-warm,casadi", help="which of the three runs of each job")
    ap.add_argument("--cache", type=Path, default=None, help="compile cache to use and keep (default: a fresh one)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "end_to_end")
    args = ap.parse_args(argv)
    py = sys.executable
    work = Path(tempfile.mkdtemp(prefix="jaxgrasp-e2e-"))
    cache = args.cache or work / "cache"
    logs = work / "logs"
    logs.mkdir(parents=True)
    jobs = {
        "sweep": lambda tag, solver: [py, "-m", "jaxgrasp.sweep", "mu=0.4:0.6",
                                      *([] if solver == "jax" else ["solver=casadi"]),
                                      "--out", str(work / f"sweep-{tag}")],
        "campaign": lambda tag, solver: [py, "-m", "jaxgrasp.campaign",
                                         *([] if solver == "jax" else ["--solver", "casadi"]),
                                         "--out", str(work / f"campaign-{tag}")],
    }
    result: dict = {
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                 text=True).stdout.strip(),
        "jobs": {},
    }
    runs = args.runs.split(",")
    for name in args.jobs.split(","):
        print(f"{name}:", flush=True)
        if name == "solve":
            if args.cache is None:
                shutil.rmtree(cache, ignore_errors=True)
            result["jobs"][name] = _solve_job(py, cache, logs, args.repeats, args.solve_baseline)
            continue
        if args.cache is None:
            shutil.rmtree(cache, ignore_errors=True)
        times, rcs = {}, {}
        for tag in ("jax-cold", "jax-warm", "casadi"):
            if tag in runs:
                times[tag], rcs[tag] = _run(jobs[name](tag, "casadi" if tag == "casadi" else "jax"), cache,
                                            logs / f"{name}-{tag}.log")
        r = {f"{t.replace('-', '_')}_s": v for t, v in times.items()}
        r.update(exit_codes=rcs, command=" ".join(jobs[name]("TAG", "jax")[1:]))
        if "casadi" in times:
            r.update({f"ratio_{t[4:]}": times[t] / times["casadi"] for t in times if t != "casadi"})
            if "jax-warm" in times:
                r["agreement"] = (_compare_sweeps if name == "sweep" else _compare_campaigns)(
                    work / f"{name}-jax-warm", work / f"{name}-casadi")
        if name == "campaign":
            r["phases"] = {t: _phases(work / f"campaign-{t}") for t in times}
            plan = {t: (p or {}).get("planning", {}).get("wall_s") for t, p in r["phases"].items()}
            if plan.get("jax-warm") and plan.get("casadi"):
                r["planning_share_warm"] = plan["jax-warm"] / plan["casadi"]
        result["jobs"][name] = r
        print(f"  {r}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    # a dated section appended per run: earlier runs (other jobs, other commits) stay
    lines = [f"## End to end: JAX against CasADi ({result['date']}, {result['machine']}, "
             f"commit {result['commit']})", "",
             "| job | JAX cold [s] | JAX warm [s] | CasADi [s] | cold ratio | warm ratio | agreement |",
             "|---|---|---|---|---|---|---|"]
    f = lambda v, nd=1: "–" if v is None else f"{v:.{nd}f}"  # noqa: E731
    for name, r in result["jobs"].items():
        if name == "solve":
            continue
        lines.append(f"| {name} | {f(r.get('jax_cold_s'))} | {f(r.get('jax_warm_s'))} | {f(r.get('casadi_s'))} | "
                     f"{f(r.get('ratio_cold'), 3)} | {f(r.get('ratio_warm'), 3)} | {r.get('agreement', '–')} |")
    if "solve" in result["jobs"]:
        r = result["jobs"]["solve"]
        lines += ["", f"`{r['command']}`, warm, against `--solver casadi`: medians of {args.repeats} fresh "
                  "processes each, alternating (CPU = user + sys of the process)", "",
                  "| command | wall [s] | CPU [s] | wall of each run [s] |", "|---|---|---|---|"]
        for name, key in (("jax", "jax_warm"), ("casadi", "casadi"), ("baseline", "baseline_warm")):
            if name not in r["runs"]:
                continue
            walls = ", ".join(f"{x['wall_s']:.2f}" for x in r["runs"][name])
            label = f"jax, tree {r['baseline_tree']}" if name == "baseline" else name
            lines.append(f"| {label} | {r[key + '_s']:.2f} | {r[key + '_cpu_s']:.2f} | {walls} |")
        lines.append(f"| ratio | {r['ratio_warm']:.3f} | | |")
    lines += _phase_table(result["jobs"].get("campaign", {}))
    md = args.out.with_suffix(".md")
    previous = md.read_text() if md.exists() else ""
    md.write_text(previous + ("\n" if previous else "") + "\n".join(lines) + "\n")
    print(f"logs in {logs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

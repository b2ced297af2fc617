"""What a user meets: the headline sweep and the main job, JAX against CasADi, cold and warm.

    python benchmarks/end_to_end.py [--jobs sweep,campaign,solve] [--repeats 5] [--out benchmarks/results/end_to_end]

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
agree (same statuses, objectives within 0.1 %). Writes ``end_to_end.{json,md}``.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", default="sweep,campaign,solve")
    ap.add_argument("--repeats", type=int, default=5, help="warm runs of each solve command (job solve)")
    ap.add_argument("--solve-baseline", type=Path,
                    help="job solve: also the warm JAX run of this jaxgrasp source tree (e.g. a git archive of an older commit)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "end_to_end")
    args = ap.parse_args(argv)
    py = sys.executable
    work = Path(tempfile.mkdtemp(prefix="jaxgrasp-e2e-"))
    cache = work / "cache"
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
    for name in args.jobs.split(","):
        print(f"{name}:", flush=True)
        shutil.rmtree(cache, ignore_errors=True)
        if name == "solve":
            result["jobs"][name] = _solve_job(py, cache, logs, args.repeats, args.solve_baseline)
            continue
        cold, rc_cold = _run(jobs[name]("jax-cold", "jax"), cache, logs / f"{name}-jax-cold.log")
        warm, rc_warm = _run(jobs[name]("jax-warm", "jax"), cache, logs / f"{name}-jax-warm.log")
        ref, rc_ref = _run(jobs[name]("casadi", "casadi"), cache, logs / f"{name}-casadi.log")
        compare = (_compare_sweeps if name == "sweep" else _compare_campaigns)(
            work / f"{name}-jax-warm", work / f"{name}-casadi")
        result["jobs"][name] = {
            "jax_cold_s": cold, "jax_warm_s": warm, "casadi_s": ref,
            "ratio_cold": cold / ref, "ratio_warm": warm / ref,
            "exit_codes": {"jax_cold": rc_cold, "jax_warm": rc_warm, "casadi": rc_ref},
            "agreement": compare,
            "command": " ".join(jobs[name]("TAG", "jax")[1:]),
        }
        print(f"  ratios: cold {cold / ref:.3f}, warm {warm / ref:.3f}; agreement {compare}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    # a dated section appended per run: earlier runs (other jobs, other commits) stay
    lines = [f"## End to end: JAX against CasADi ({result['date']}, {result['machine']}, "
             f"commit {result['commit']})", "",
             "| job | JAX cold [s] | JAX warm [s] | CasADi [s] | cold ratio | warm ratio | agreement |",
             "|---|---|---|---|---|---|---|"]
    for name, r in result["jobs"].items():
        if name == "solve":
            continue
        lines.append(f"| {name} | {r['jax_cold_s']:.1f} | {r['jax_warm_s']:.1f} | {r['casadi_s']:.1f} | "
                     f"{r['ratio_cold']:.3f} | {r['ratio_warm']:.3f} | {r['agreement']} |")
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
    md = args.out.with_suffix(".md")
    previous = md.read_text() if md.exists() else ""
    md.write_text(previous + ("\n" if previous else "") + "\n".join(lines) + "\n")
    print(f"logs in {logs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

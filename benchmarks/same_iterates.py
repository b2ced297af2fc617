"""Record the solver's iterates on the eight campaign cases, or compare two records.

    python benchmarks/same_iterates.py --out base.json          # run (one process, 8 solves)
    python benchmarks/same_iterates.py --compare base.json new.json
    python -m jaxgrasp.generate --kind perturbed --n 12 --out /tmp/pert   # H-style perturbed set
    python benchmarks/same_iterates.py --scenarios /tmp/pert --repeat 3 --out new_pert.json
    PYTHONPATH=/tmp/old python benchmarks/same_iterates.py ... --out old_pert.json  # tree before

With ``--scenarios DIR`` the cases are the TOML files of DIR x both variants (read by each
tree's own ``load_scenario``, so the tree compared against needs no generator of its own).
``--repeat R`` times each solve R more times after the first (warm, compile excluded) and
records the median: run the two trees' processes alternately for a same-run timing.

A restructuring of the solver that keeps its arithmetic must take the same number of
inner (Newton) and outer iterations on every case, end in the same status and phase, and
reach the same objective to 1e-10 relative. Cases: the bundled scenarios 3D1, 3D2, 6D1,
6D2 x variants const, vary; reduced formulation, N = 100, 4 constraint points.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = [(s, v) for s in ("3D1", "3D2", "6D1", "6D2") for v in ("const", "vary")]
KEYS_EXACT = ("inner_iterations", "outer_iterations", "status", "pbm")
RTOL = 1e-10


def record(out: Path, scenarios: Path | None = None, repeat: int = 0, commit: str | None = None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxgrasp
    from jaxgrasp.planning.planner import solve_ocp
    from jaxgrasp.ocp.problem import OCPOptions
    from jaxgrasp.model.scenario import load_scenario

    src = Path(jaxgrasp.__file__).resolve().parent
    if commit is None:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=src).stdout.strip() or str(src)
    cases = CASES if scenarios is None else [
        (str(f), v) for f in sorted(Path(scenarios).glob("*.toml")) for v in ("const", "vary")]
    if not cases:
        raise SystemExit(f"{scenarios}: no .toml scenario files")
    try:   # trees since the layering change load without choosing the IK branches: choose them once,
        from jaxgrasp.model.arms import ensure_ik   # outside the timed solves (older trees did it on loading)
    except ImportError:
        ensure_ik = lambda s: s   # noqa: E731
    rows = []
    for name, variant in cases:
        scn, opts = ensure_ik(load_scenario(name)), OCPOptions(variant=variant)
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve_ocp(scn, opts))
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            jax.block_until_ready(solve_ocp(scn, opts))
            times.append(time.perf_counter() - t0)
        row = {"case": f"{Path(name).stem} {variant}", "objective": float(sol.objective), "t_e": float(sol.t_e),
               "inner_iterations": int(sol.inner_iterations), "outer_iterations": int(sol.outer_iterations),
               "status": int(sol.status), "pbm": bool(sol.pbm), "seconds": first,
               "warm_seconds": statistics.median(times) if times else None}
        print(json.dumps(row), flush=True)
        rows.append(row)
    out.write_text(json.dumps({"commit": commit, "source": str(src), "rows": rows}, indent=1))
    return 0


def compare(a: Path, b: Path) -> int:
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    timed = all(r.get("warm_seconds") for r in ra["rows"] + rb["rows"])
    ok = True
    print(f"| case | inner {ra['commit'][:7]} / {rb['commit'][:7]} | outer | status | pbm | objective (before) "
          f"| objective (after) | rel. diff | t_e rel. diff |" + (" warm s before / after |" if timed else ""))
    print("|---|---|---|---|---|---|---|---|---|" + ("---|" if timed else ""))
    ratios = []
    for x, y in zip(ra["rows"], rb["rows"], strict=True):
        assert x["case"] == y["case"]
        rel = abs(x["objective"] - y["objective"]) / abs(x["objective"])
        rel_t = abs(x["t_e"] - y["t_e"]) / abs(x["t_e"])
        same = all(x[k] == y[k] for k in KEYS_EXACT) and rel <= RTOL
        ok &= same
        cell = ""
        if timed:
            ratios.append(y["warm_seconds"] / x["warm_seconds"])
            cell = f" {x['warm_seconds']:.3f} / {y['warm_seconds']:.3f} |"
        print(f"| {x['case']} | {x['inner_iterations']} / {y['inner_iterations']} | {x['outer_iterations']} / "
              f"{y['outer_iterations']} | {x['status']} / {y['status']} | {x['pbm']} / {y['pbm']} | "
              f"{x['objective']:.12f} | {y['objective']:.12f} | {rel:.1e} | {rel_t:.1e} |" + cell
              + ("" if same else " **DIFFERS**"))
    if ratios:
        ratios.sort()
        print(f"warm time after/before: median {ratios[len(ratios) // 2]:.3f}, "
              f"range {ratios[0]:.3f}-{ratios[-1]:.3f} over {len(ratios)} cases")
    print("same iterates" if ok else "DIFFERENT")
    return 0 if ok else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path)
    ap.add_argument("--scenarios", type=Path, help="folder of scenario TOML files (default: the eight campaign cases)")
    ap.add_argument("--repeat", type=int, default=0, help="warm re-solves timed per case (median recorded)")
    ap.add_argument("--commit", help="label of the tree (default: its git HEAD)")
    a = ap.parse_args(argv)
    if a.compare:
        return compare(*a.compare)
    if a.out is None:
        ap.error("--out or --compare")
    return record(a.out, a.scenarios, a.repeat, a.commit)


if __name__ == "__main__":
    sys.exit(main())

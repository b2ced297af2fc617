"""Record the solver's iterates on the eight campaign cases, or compare two records.

    python benchmarks/same_iterates.py --out base.json          # run (one process, 8 solves)
    python benchmarks/same_iterates.py --compare base.json new.json

A restructuring of the solver that keeps its arithmetic must take the same number of
inner (Newton) and outer iterations on every case, end in the same status and phase, and
reach the same objective to 1e-10 relative. Cases: the bundled scenarios 3D1, 3D2, 6D1,
6D2 x variants const, vary; reduced formulation, N = 100, 4 constraint points.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

CASES = [(s, v) for s in ("3D1", "3D2", "6D1", "6D2") for v in ("const", "vary")]
KEYS_EXACT = ("inner_iterations", "outer_iterations", "status", "pbm")
RTOL = 1e-10


def record(out: Path) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxgrasp.planner import solve_ocp
    from jaxgrasp.problem import OCPOptions
    from jaxgrasp.scenario import load_scenario

    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    rows = []
    for name, variant in CASES:
        t0 = time.perf_counter()
        sol = jax.block_until_ready(solve_ocp(load_scenario(name), OCPOptions(variant=variant)))
        row = {"case": f"{name} {variant}", "objective": float(sol.objective), "t_e": float(sol.t_e),
               "inner_iterations": int(sol.inner_iterations), "outer_iterations": int(sol.outer_iterations),
               "status": int(sol.status), "pbm": bool(sol.pbm), "seconds": time.perf_counter() - t0}
        print(json.dumps(row), flush=True)
        rows.append(row)
    out.write_text(json.dumps({"commit": commit, "rows": rows}, indent=1))
    return 0


def compare(a: Path, b: Path) -> int:
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    ok = True
    print(f"| case | inner {ra['commit'][:7]} / {rb['commit'][:7]} | outer | status | pbm | objective (before) "
          f"| objective (after) | rel. diff | t_e rel. diff |")
    print("|---|---|---|---|---|---|---|---|---|")
    for x, y in zip(ra["rows"], rb["rows"], strict=True):
        assert x["case"] == y["case"]
        rel = abs(x["objective"] - y["objective"]) / abs(x["objective"])
        rel_t = abs(x["t_e"] - y["t_e"]) / abs(x["t_e"])
        same = all(x[k] == y[k] for k in KEYS_EXACT) and rel <= RTOL
        ok &= same
        print(f"| {x['case']} | {x['inner_iterations']} / {y['inner_iterations']} | {x['outer_iterations']} / "
              f"{y['outer_iterations']} | {x['status']} / {y['status']} | {x['pbm']} / {y['pbm']} | "
              f"{x['objective']:.12f} | {y['objective']:.12f} | {rel:.1e} | {rel_t:.1e} |"
              + ("" if same else " **DIFFERS**"))
    print("same iterates" if ok else "DIFFERENT")
    return 0 if ok else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path)
    a = ap.parse_args(argv)
    if a.compare:
        return compare(*a.compare)
    if a.out is None:
        ap.error("--out or --compare")
    return record(a.out)


if __name__ == "__main__":
    sys.exit(main())

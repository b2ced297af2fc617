"""Plan every bundled scenario (3D1, 3D2, 6D1, 6D2) x variant (const, vary) and report.

    python experiments/plan_all.py [--solver jax|casadi] [--formulation reduced|full]
                                   [--N 100] [--node-only] [--out runs/plans]

The planning half of the main job ``python -m jaxgrasp.campaign`` (which also cross-checks
every plan against IPOPT and rolls it out in the simulated cell).

For each plan it writes PLAN.json (the keys of ``python -m jaxgrasp.solve --json``) and
PLAN.png (the paper's Figs. 8-12 for that plan), and prints a table in the layout of the
paper's Tables 1-2 with the fine-grid constraint check of every plan. Exit code 0 when
every plan converged and passed its fine-grid check.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from jaxgrasp.model import arms
from jaxgrasp.ocp.plots import plot_plan
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario
from jaxgrasp.planning.backends import run_casadi, run_jax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--solver", choices=("jax", "casadi"), default="jax")
    ap.add_argument("--formulation", choices=("reduced", "full"), default="reduced")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--node-only", action="store_true")
    ap.add_argument("--scenarios", default=",".join(BUNDLED))
    ap.add_argument("--out", type=Path, default=Path("runs/plans"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    rows, ok = [], True
    for name in args.scenarios.split(","):
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        for variant in ("const", "vary"):
            opts = OCPOptions(variant=variant, formulation=args.formulation, N=args.N,
                              constraint_points=1 if args.node_only else 4)
            rec, ver = (run_casadi if args.solver == "casadi" else run_jax)(scn, opts)
            stem = f"{name}_{variant}_{args.formulation}_{args.solver}"
            (args.out / f"{stem}.json").write_text(json.dumps(rec, indent=1))
            plot_plan(scn, ver, f"{name} {variant} {args.formulation} ({args.solver})", args.out / f"{stem}.png")
            passed = rec["status"] == "converged" and ver.within()
            ok &= passed
            rows.append((name, variant, rec, ver, passed))
            print(f"{name:4s} {variant:5s} {rec['status']:10s} t_e={rec['t_e']:.3f} s  f_p(0)={rec['f_p0']:.2f} N  "
                  f"f_p,max={rec['f_p_max']:.2f} N  f_p,med={rec['f_p_mean']:.2f} N  "
                  f"worst violation {ver.worst()[0]}={ver.worst()[1]:.2e}  ({rec['solve_time_s']:.2f} s)",
                  flush=True)
    print()
    print("| scenario | variant | status | t_e [s] | f_p(0) [N] | f_p,max [N] | f_p,med [N] | max |r_dot| | max |r_ddot| |"
          " max |omega| | max |omega_dot| | max qdot ratio | fine-grid check |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, variant, rec, ver, passed in rows:
        print(f"| {name} | {variant} | {rec['status']} | {rec['t_e']:.3f} | {rec['f_p0']:.2f} | {rec['f_p_max']:.2f} | "
              f"{rec['f_p_mean']:.2f} | {rec['max_speed']:.2f} | {rec['max_accel']:.2f} | {rec['max_omega']:.2f} | "
              f"{rec['max_omega_dot']:.2f} | {rec['max_joint_speed_ratio']:.4f} | {'pass' if passed else 'FAIL'} |")
    print(f"\nplans and figures in {args.out}/")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""The C back end's figures on the campaign and the robust-rollout corners, for comparing trees.

Why: a change of the C back end's loop or controller must leave its figures (hold/lost
verdicts, slip, force-tracking error) as they were; this runs the same rollouts in whatever
``jaxgrasp`` is importable (choose the tree with PYTHONPATH) and compares two such runs.
Results: ``benchmarks/results/rollout_speed.md``.

    # once: the robust-rollout plans (nominal and robust, 3D1 const, the default set)
    python benchmarks/rollout_c_figures.py plans --out /tmp/robust_plans.json
    # in each tree
    PYTHONPATH=TREE python benchmarks/rollout_c_figures.py run --plans /tmp/robust_plans.json \
        --out /tmp/figures_TREE.json [--controller numpy|jax]
    python benchmarks/rollout_c_figures.py compare /tmp/figures_before.json /tmp/figures_after.json

The campaign rows are the stored CasADi plans of ``experiments/results/plans`` at their own
mu and at mu_true = 3 (as ``experiments/robustness_mu.py --campaign``); the corner rows are
those of ``experiments/robust_rollout.py`` (each corner, then the mu_true grid at the heaviest
mass).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
KEYS = ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_r_max",
        "eps_l_med", "eps_r_med", "slip_started", "dropped")
SET = "mu=0.40:0.50,mass=1.82:2.22,com_offset.0=0.02:0.04"


def _centre_scenario(scenario: str, spec_text: str):
    from jaxgrasp.model import arms, uncertainty as robust
    from jaxgrasp.model.scenario import load_scenario

    base = arms.resolve_ik(load_scenario(scenario))
    spec = robust.parse_spec(spec_text.split(","), base)
    return arms.resolve_ik(robust.centre(spec, base)), spec


def make_plans(out: Path, scenario: str = "3D1", variant: str = "const", N: int = 100) -> None:
    """Solve the nominal and the robust plan of ``experiments/robust_rollout.py`` once."""
    from jaxgrasp.planning import planner, robust as robust_plan
    from jaxgrasp.ocp.problem import OCPOptions

    scn, spec = _centre_scenario(scenario, SET)
    opts = OCPOptions(variant=variant, N=N)
    nom = planner.solve_ocp(scn, opts)
    rob = robust_plan.solve_robust(scn, spec, opts).solution
    rec = {"scenario": scenario, "variant": variant, "set": SET,
           "plans": {k: {"t_e": float(p.t_e), "x": np.asarray(p.x).tolist(), "u": np.asarray(p.u).tolist()}
                     for k, p in (("nominal", nom), ("robust", rob))}}
    out.write_text(json.dumps(rec))


def _metrics(r) -> dict:
    m = r.metrics
    return {**{k: m[k] for k in KEYS}, "wall_s": r.wall_s}


def run(plans_path: Path, out: Path, controller: str | None = None, part: str = "all") -> None:
    """The rollouts of the comparison (``part``: all, campaign or corners) in the importable
    tree; writes {label: metrics}."""
    import jaxgrasp  # noqa: F401  (float64)
    from jaxgrasp.model import arms, uncertainty as robust
    from jaxgrasp import sim as ro
    from jaxgrasp.model.scenario import bundled_path, load_scenario

    kw = {} if controller is None else {"controller": controller}

    class _Rows(dict):    # written after every rollout: a run stopped early keeps what it did
        def __setitem__(self, key, value):
            super().__setitem__(key, value)
            out.write_text(json.dumps(self, indent=1))

    rows = _Rows()
    t0 = time.perf_counter()
    for name in ("3D1", "3D2", "6D1", "6D2") if part in ("all", "campaign") else ():
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        for variant in ("const", "vary"):
            plan = ro.as_plan(ROOT / "experiments" / "results" / "plans" / f"{name}_{variant}_reduced_casadi.json")
            for mu in (float(scn.mu), 3.0):
                rows[f"campaign {name} {variant} mu={mu:g}"] = _metrics(ro.rollout(scn, plan, mu, **kw))
            print(f"{name} {variant} ({time.perf_counter() - t0:.0f} s)", flush=True)
    if part == "campaign":
        out.write_text(json.dumps(rows, indent=1))
        return
    rec = json.loads(plans_path.read_text())
    scn, spec = _centre_scenario(rec["scenario"], rec["set"])
    plans = {k: ro.as_plan(v) for k, v in rec["plans"].items()}
    corners = robust.vertices(spec, scn)
    for c in corners:
        com = np.asarray([c["com_offset.0"], c["com_offset.1"]], dtype=float)
        for k, p in plans.items():
            rows[f"corner {robust.label(c)} {k}"] = _metrics(
                ro.rollout(scn, p, float(c["mu"]), mass=float(c["mass"]), com_offset=com, **kw))
    print(f"corners ({time.perf_counter() - t0:.0f} s)", flush=True)
    m_hi = spec.interval("mass", scn)[1]
    c0 = np.asarray([corners[0]["com_offset.0"], corners[0]["com_offset.1"]], dtype=float)
    for mu in np.linspace(0.3, 0.6, 7):
        for k, p in plans.items():
            rows[f"mu_true={mu:.3f} mass={m_hi:g} {k}"] = _metrics(
                ro.rollout(scn, p, float(mu), mass=float(m_hi), com_offset=c0, **kw))
    print(f"mu sweep ({time.perf_counter() - t0:.0f} s)", flush=True)
    out.write_text(json.dumps(rows, indent=1))


def _verdict(m: dict) -> str:
    return "LOST" if (m["slip_started"] or m["dropped"]) else "holds"


def _rel(a, b) -> float:
    if a is None or b is None:
        return 0.0 if a is b else math.inf
    return abs(b - a) / max(abs(a), 1e-300)


def compare(before: Path, after: Path) -> str:
    """Markdown table: verdicts, slip, eps of two runs, and the largest relative changes."""
    A = json.loads(before.read_text())
    B = {}
    for p in after.parent.glob(after.name):     # the after run may come in parts (a glob)
        B.update(json.loads(p.read_text()))
    L = ["| rollout | verdict before / after | slip before / after [mm] | rel. | "
         "eps_l max before / after [%] | eps_r max before / after [%] | eps_l med before / after [%] | "
         "max rel. eps change (held) |", "|---|---|---|---|---|---|---|---|"]
    worst = {"slip_held": 0.0, "eps_held": 0.0, "verdicts_differ": 0}
    missing = [k for k in A if k not in B]
    A = {k: a for k, a in A.items() if k in B}
    for key, a in A.items():
        b = B[key]
        va, vb = _verdict(a), _verdict(b)
        worst["verdicts_differ"] += va != vb
        rs = _rel(a["slip_max_mm"], b["slip_max_mm"])
        re = max(_rel(a[k], b[k]) for k in ("eps_l_max", "eps_r_max", "eps_l_med", "eps_r_med"))
        if va == "holds":
            worst["slip_held"] = max(worst["slip_held"], rs)
            worst["eps_held"] = max(worst["eps_held"], re)
        L.append(f"| {key} | {va} / {vb} | {a['slip_max_mm']:.4g} / {b['slip_max_mm']:.4g} | {rs:.1e} | "
                 f"{a['eps_l_max']:.4g} / {b['eps_l_max']:.4g} | {a['eps_r_max']:.4g} / {b['eps_r_max']:.4g} | "
                 f"{a['eps_l_med']:.4g} / {b['eps_l_med']:.4g} | {re:.1e} |")
    wa = sum(a["wall_s"] for a in A.values())
    wb = sum(B[k]["wall_s"] for k in A)
    L += ["", (f"{len(missing)} rollouts not in the after run. " if missing else "") + f"{len(A)} rollouts; verdicts that differ: {worst['verdicts_differ']}; over the held "
          f"rollouts the largest relative change of the slip is {worst['slip_held']:.2e} and of "
          f"eps (max and med, both pads) {worst['eps_held']:.2e}; loop wall time "
          f"{wa:.1f} s before, {wb:.1f} s after."]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plans")
    p.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("run")
    r.add_argument("--plans", type=Path, required=True)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--controller", default=None, help="the C back end's controller (default: its default)")
    r.add_argument("--part", default="all", choices=("all", "campaign", "corners"))
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    a = ap.parse_args(argv)
    if a.cmd == "plans":
        make_plans(a.out)
    elif a.cmd == "run":
        run(a.plans, a.out, a.controller, a.part)
    else:
        print(compare(a.before, a.after))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Simulation check of a robust plan: the robust and the nominal plan rolled out in
the simulated cell (C MuJoCo) at every corner of the uncertainty set, and slip against mu_true.

    python experiments/robust_rollout.py [--scenario 3D1] [--variant const] [--N 100]
        [--set mu=0.40:0.50,mass=1.82:2.22,com_offset.0=0.02:0.04] [--mu-true 0.30:0.60:7]
        [--out-dir experiments/results]

The nominal plan is planned for the set's centre (mu, mass, COM at the midpoints); the robust
plan for the whole set (jaxgrasp.planning.robust). Both run in the same cell and controller (the
scenario at the centre), the box's true friction, mass and COM set to each corner in turn; a
plan holds at a corner when the box neither slips past the threshold (RolloutConfig:
slip_threshold_mm, rot_threshold_deg) nor drops. Then both at mu_true on a grid with the
heaviest mass and the first corner's COM. Writes robust_rollout_{scenario}_{variant}.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import arms, uncertainty as robust
from jaxgrasp.planning import planner, robust as robust_plan
from jaxgrasp import sim as ro
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.runtime.provenance import provenance
from jaxgrasp.model.scenario import load_scenario

HERE = Path(__file__).resolve().parent


def _roll(scn, plan, mu, mass, com) -> dict:
    m = ro.rollout(scn, plan, float(mu), mass=float(mass), com_offset=np.asarray(com, dtype=float)).metrics
    return {"mu_true": float(mu), "mass": float(mass), "com_offset": [float(c) for c in com],
            "slip_max_mm": float(m["slip_max_mm"]), "rot_slip_max_deg": float(m["rot_slip_max_deg"]),
            "slip_started": bool(m["slip_started"]), "dropped": bool(m["dropped"]),
            "holds": not (bool(m["slip_started"]) or bool(m["dropped"])),
            "friction_use_max": max(float(m["friction_use_max_l"]), float(m["friction_use_max_r"]))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", default="const", choices=("const", "vary"))
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--set", default="mu=0.40:0.50,mass=1.82:2.22,com_offset.0=0.02:0.04")
    ap.add_argument("--mu-true", default="0.30:0.60:7")
    ap.add_argument("--out-dir", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    opts = OCPOptions(variant=a.variant, N=a.N)
    base = arms.resolve_ik(load_scenario(a.scenario))
    spec = robust.parse_spec(a.set.split(","), base)
    centre = {k: 0.5 * (lo + hi) for k, lo, hi in spec.intervals}   # recorded in the JSON
    scn = arms.resolve_ik(robust.centre(spec, base))
    nom = planner.solve_ocp(scn, opts)
    rp = robust_plan.solve_robust(scn, spec, opts)
    rob = rp.solution
    print(f"nominal (centre) t_e = {float(nom.t_e):.4f} s f_p(0) = {float(nom.x[0, 1]):.2f} N "
          f"({nom.status_enum.label}); robust t_e = {float(rob.t_e):.4f} s f_p(0) = {float(rob.x[0, 1]):.2f} N "
          f"({rp.status}, worst re-check {rp.check.worst:.3g} N)", flush=True)
    nom_chk = robust_plan.check(scn, spec, nom.t_e, nom.x, nom.u)
    corners = robust.vertices(spec, scn)
    plans = {"nominal": nom, "robust": rob}
    out = {"provenance": provenance(), "scenario": a.scenario, "variant": a.variant, "N": a.N,
           "set": spec.to_json(), "centre": centre,
           "plans": {k: {"t_e": float(p.t_e), "f_p0": float(p.x[0, 1])} for k, p in plans.items()},
           "fine_grid_worst_violation_N": {"nominal": nom_chk.worst, "robust": rp.check.worst},
           "corners": {k: [] for k in plans}, "mu_sweep": {k: [] for k in plans}}
    t0 = time.perf_counter()
    for c in corners:
        for k, p in plans.items():
            r = _roll(scn, p, c["mu"], c["mass"], [c["com_offset.0"], c["com_offset.1"]])
            out["corners"][k].append(r)
            print(f"  corner {robust.label(c)}: {k:7s} slip {r['slip_max_mm']:.3f} mm, "
                  f"{'holds' if r['holds'] else 'LOST'} ({time.perf_counter() - t0:.0f} s)", flush=True)
    lo, hi, n = a.mu_true.split(":")
    mus = np.linspace(float(lo), float(hi), int(n))
    m_hi = spec.interval("mass", scn)[1]
    c0 = [corners[0]["com_offset.0"], corners[0]["com_offset.1"]]
    for mu in mus:
        for k, p in plans.items():
            out["mu_sweep"][k].append(_roll(scn, p, mu, m_hi, c0))
        print(f"  mu_true {mu:.3f}: " + ", ".join(f"{k} {out['mu_sweep'][k][-1]['slip_max_mm']:.3f} mm"
                                                  for k in plans), flush=True)
    stem = a.out_dir / f"robust_rollout_{a.scenario}_{a.variant}"
    a.out_dir.mkdir(parents=True, exist_ok=True)
    stem.with_suffix(".json").write_text(json.dumps(out, indent=1))
    md = [f"# Robust vs nominal plan in the simulated cell ({a.scenario} {a.variant}, N = {a.N})", "",
          f"`python experiments/robust_rollout.py --scenario {a.scenario} --variant {a.variant}`. Set: "
          + ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, lo, hi in spec.intervals)
          + f". Nominal plan for the centre: t_e = {float(nom.t_e):.4f} s, f_p(0) = {float(nom.x[0, 1]):.2f} N, "
          f"fine-grid worst violation over the set {nom_chk.worst:.3g} N; robust plan: t_e = {float(rob.t_e):.4f} s, "
          f"f_p(0) = {float(rob.x[0, 1]):.2f} N, worst violation {rp.check.worst:.3g} N. C MuJoCo rollouts; "
          "holds = no slip past the threshold and no drop.", "",
          "| corner | nominal slip [mm] | nominal | robust slip [mm] | robust |", "|---|---|---|---|---|"]
    for c, rn, rr in zip(corners, out["corners"]["nominal"], out["corners"]["robust"]):
        md.append(f"| {robust.label(c)} | {rn['slip_max_mm']:.3f} | {'holds' if rn['holds'] else 'LOST'} | "
                  f"{rr['slip_max_mm']:.3f} | {'holds' if rr['holds'] else 'LOST'} |")
    md += ["", f"Slip against mu_true (mass {m_hi:g} kg, com_offset {c0}):", "",
           "| mu_true | nominal slip [mm] | robust slip [mm] |", "|---|---|---|"]
    for rn, rr in zip(out["mu_sweep"]["nominal"], out["mu_sweep"]["robust"]):
        md.append(f"| {rn['mu_true']:.3f} | {rn['slip_max_mm']:.3f}{'' if rn['holds'] else ' (lost)'} | "
                  f"{rr['slip_max_mm']:.3f}{'' if rr['holds'] else ' (lost)'} |")
    stem.with_suffix(".md").write_text("\n".join(md) + "\n")
    _plot(out, spec, stem.with_suffix(".png"))
    print("\n".join(md))
    return 0


def _plot(out: dict, spec, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, mk in (("nominal", "o-"), ("robust", "s-")):
        rows = out["mu_sweep"][k]
        ax.semilogy([r["mu_true"] for r in rows], [max(r["slip_max_mm"], 1e-3) for r in rows], mk,
                    label=f"{k} (t_e = {out['plans'][k]['t_e']:.2f} s)")
    lo, hi = out["set"].get("mu", [None, None])
    if lo is not None:
        ax.axvspan(lo, hi, color="g", alpha=0.1, label="set's mu interval")
    ax.axhline(1.0, color="gray", ls=":", lw=0.8, label="slip threshold 1 mm")
    ax.set_xlabel("true friction mu_true")
    ax.set_ylabel("max slip [mm]")
    ax.set_title(f"{out['scenario']} {out['variant']}: slip against mu_true (heaviest mass)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

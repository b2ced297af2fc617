"""Robustness of a campaign plan to the true friction: slip against mu_true.

    python experiments/robustness_mu.py [--scenario 3D1] [--variant const] [--plan PLAN.json]
        [--mu 0.2:0.7:11] [--mass M1,M2,..] [--com-dx D1,D2,..] [--batch B]
        [--backend mjx|c] [--out-dir experiments/results] [--tag TAG]
    python experiments/robustness_mu.py --campaign [--out-dir experiments/results]

The plan (``--plan``; default the CasADi reference's experiments/results/plans/
{scenario}_{variant}_reduced_casadi.json, else solved here, reduced formulation, N = 100)
assumes the scenario's mu and keeps every contact inside the cone of mu* = safety * mu.
The same plan is executed in the simulated cell for each world of the grid mu_true x mass x
COM offset (``--mass`` in kg, default the scenario's; ``--com-dx``: offsets in m added to
the scenario's e_x, default 0), MJX: vmapped, jitted chunks of ``--batch`` worlds (one
compile; the last chunk is padded), ``--backend c``: a C MuJoCo loop. Expected: no slip
beyond the cell's mu-independent floor (0.1-0.4 mm, jaxgrasp.sim.metrics) for mu_true at and
above the plan's mu; slip setting in below, between mu* and the static requirement
m g / (2 f_p(0)) and below. On a GPU (>= 1024 worlds)::

    python experiments/robustness_mu.py --mu 0.2:0.7:32 --mass 1.5,2.022,2.5,3.0 \
        --com-dx=-0.02,0,0.02,0.04 --batch 1024 --tag gpu

``--campaign`` runs the eight campaign plans (four scenarios, const and vary) in C MuJoCo
at their own mu and at mu_true = 3 (the mu-independent floor), and writes the slip /
force-accuracy table (the paper's Table 3 for the simulation).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import arms
from jaxgrasp import sim as ro
from jaxgrasp.model.scenario import GRAVITY, bundled_path, load_scenario

HERE = Path(__file__).resolve().parent
KEYS = ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_l_med",
        "eps_r_max", "eps_r_med", "slip_started_s", "friction_use_max_l", "friction_use_max_r",
        "dropped", "dropped_s")


def parse_range(text: str) -> np.ndarray:
    """'lo:hi:n' -> n values from lo to hi; 'a,b,c' -> a list."""
    if ":" in text:
        lo, hi, n = text.split(":")
        return np.linspace(float(lo), float(hi), int(n))
    return np.array([float(x) for x in text.split(",")])


def campaign_plan(scn, variant: str, plan_path: str | None = None) -> ro.Plan:
    if plan_path:
        return ro.as_plan(plan_path)
    stored = HERE / "results" / "plans" / f"{scn.name}_{variant}_reduced_casadi.json"
    if stored.exists():
        return ro.as_plan(stored)
    from jaxgrasp.reference import solve_casadi

    cs = solve_casadi(scn, variant=variant, formulation="reduced", N=100)
    if cs.status != "converged":
        raise RuntimeError(f"{scn.name} {variant}: CasADi reference did not converge ({cs.message})")
    return ro.as_plan(cs)


def sweep_grid(scn, plan: ro.Plan, mus, masses, coms, backend: str,
               batch: int = 64) -> tuple[dict, dict]:
    """Metrics (dict of lists, one entry per world, mu fastest) of the plan's rollouts over
    the grid mu_true x mass x com_offset, and timing info."""
    grid = [(mu, m, c) for c in coms for m in masses for mu in mus]
    W = len(grid)
    t0 = time.perf_counter()
    info = {"backend": backend, "worlds": W, "jax_backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()]}
    if backend == "mjx":
        B = max(1, min(batch, W))
        n_steps = ro.RolloutConfig().n_steps(float(plan.t_e))
        f = ro.batch_metrics_fn(scn, n_steps)
        arr = np.array([[mu, m, c[0], c[1]] for mu, m, c in grid])
        rows, compile_s = [], None
        for i in range(0, W, B):
            chunk = arr[i:i + B]
            k = len(chunk)
            if k < B:
                chunk = np.concatenate([chunk, np.repeat(chunk[-1:], B - k, 0)])
            args = (jnp.asarray(chunk[:, 0]), jnp.asarray(chunk[:, 1]), jnp.asarray(chunk[:, 2:4]), plan)
            if compile_s is None:
                tc = time.perf_counter()
                f = f.lower(*args).compile()
                compile_s = time.perf_counter() - tc
            met = jax.tree.map(np.asarray, jax.block_until_ready(f(*args)))
            rows += [ro.metrics_to_json({kk: v[j] for kk, v in met.as_dict().items()}) for j in range(k)]
            print(f"  chunk {i // B + 1}/{-(-W // B)} done, {time.perf_counter() - t0:.1f} s", flush=True)
        info.update(batch=B, compile_s=compile_s)
    else:
        rows = [ro.rollout(scn, plan, float(mu), mass=float(m), com_offset=c).metrics
                for mu, m, c in grid]
    wall = time.perf_counter() - t0
    sim_s = ro.RolloutConfig().n_steps(float(plan.t_e)) * ro.RolloutConfig().dt
    info.update(wall_s=wall, simulated_s_per_world=sim_s,
                world_sim_s_per_wall_s=W * sim_s / (wall - (info.get("compile_s") or 0.0)))
    table = {k: [r[k] for r in rows] for k in rows[0]}
    table["mu_true"] = [float(g[0]) for g in grid]
    table["mass"] = [float(g[1]) for g in grid]
    table["com_offset"] = [[float(x) for x in g[2]] for g in grid]
    return table, info


def nominal_rows(scn, table: dict) -> tuple[dict, np.ndarray]:
    """The worlds of ``table`` with the scenario's mass and COM offset (or, if none, the
    first mass / offset of the grid), sorted by mu_true."""
    m = np.asarray(table["mass"]); c = np.asarray(table["com_offset"])
    m0 = float(scn.mass) if np.any(np.isclose(m, float(scn.mass))) else m[0]
    c0 = np.asarray(scn.com_offset) if np.any(np.all(np.isclose(c, np.asarray(scn.com_offset)), 1)) else c[0]
    sel = np.where(np.isclose(m, m0) & np.all(np.isclose(c, c0), 1))[0]
    sel = sel[np.argsort(np.asarray(table["mu_true"])[sel])]
    sub = {k: [v[i] for i in sel] for k, v in table.items()}
    return sub, np.asarray(sub["mu_true"])


def plot_sweep(scn, plan, mus, table, out: Path, thr_mm: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fp0 = float(plan.x[0, 1])
    mu_static = float(scn.mass) * GRAVITY / (2 * fp0)
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    table, mus = nominal_rows(scn, table)
    slip = np.maximum(np.asarray(table["slip_max_mm"], dtype=float), 1e-3)
    a = ax[0]
    a.semilogy(mus, slip, "o-", label="max tangential slip [mm]")
    rot = np.maximum(np.asarray(table["rot_slip_max_deg"], dtype=float), 1e-4)
    a.semilogy(mus, rot, "s--", label="max rotation about the normal [deg]")
    a.axhline(thr_mm, color="gray", lw=0.8, ls=":", label=f"slip threshold {thr_mm:g} mm")
    drop = np.array([d is not None for d in table.get("dropped_s", [None] * len(mus))], bool)
    if drop.any():
        a.semilogy(mus[drop], slip[drop], "kx", ms=10, mew=2, label="dropped (the slip is the fall)")
    for x, lab, c in ((float(scn.mu), r"plan $\mu$", "k"), (float(scn.mu_star), r"$\mu^*$ (constraints)", "r"),
                      (mu_static, r"$mg/(2f_p(0))$", "b")):
        a.axvline(x, color=c, ls="--", lw=1, label=f"{lab} = {x:.3f}")
    a.set_xlabel(r"true friction $\mu_{true}$")
    a.set_ylabel("slip over the rollout")
    a.set_title(f"{scn.name}: plan for mu = {float(scn.mu):.3f}, t_e = {float(plan.t_e):.2f} s")
    a.legend(fontsize=7)
    a = ax[1]
    a.plot(mus, table["eps_l_max"], "o-", label=r"$\varepsilon_{l,max}$")
    a.plot(mus, table["eps_r_max"], "o-", label=r"$\varepsilon_{r,max}$")
    a.plot(mus, table["eps_l_med"], "s--", label=r"$\varepsilon_{l,med}$")
    a.plot(mus, table["eps_r_med"], "s--", label=r"$\varepsilon_{r,med}$")
    a.axvline(float(scn.mu_star), color="r", ls="--", lw=1)
    a.set_ylim(-50, 100)
    a.set_xlabel(r"true friction $\mu_{true}$")
    a.set_ylabel("% (eqs. 36-37)")
    a.set_title("normal-force accuracy")
    a.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def run_campaign(out_dir: Path, mu_high: float = 3.0) -> Path:
    rows = []
    for name in ("3D1", "3D2", "6D1", "6D2"):
        scn = arms.resolve_ik(load_scenario(bundled_path(name)))
        for variant in ("const", "vary"):
            plan = campaign_plan(scn, variant)
            res = ro.rollout(scn, plan)
            hi = ro.rollout(scn, plan, mu_high).metrics
            m = res.metrics
            rows.append({"scenario": name, "variant": variant, "t_e": float(plan.t_e),
                         "f_p0": float(plan.x[0, 1]), "mu_true": float(scn.mu),
                         "mu_star": float(scn.mu_star),
                         **{k: m[k] for k in KEYS}, "fN_err_max_l": m["fN_err_max_l"],
                         "fN_err_max_r": m["fN_err_max_r"],
                         "slip_before_motion_mm": m["slip_before_motion_mm"],
                         "slip_max_mm_at_mu_high": hi["slip_max_mm"], "mu_high": mu_high,
                         "wall_s": res.wall_s})
            print(f"{name} {variant:5s} slip {m['slip_max_mm']:.3f} mm (at mu {mu_high:g}: "
                  f"{hi['slip_max_mm']:.3f}), rot {m['rot_slip_max_deg']:.3f} deg, "
                  f"track {m['track_err_max_mm']:.3f} mm, eps_l {m['eps_l_max']:.1f}/{m['eps_l_med']:.2f} %, "
                  f"eps_r {m['eps_r_max']:.1f}/{m['eps_r_med']:.2f} %, use {m['friction_use_max_l']:.3f}/"
                  f"{m['friction_use_max_r']:.3f}, slip_started {m['slip_started_s']}", flush=True)
    out = out_dir / "campaign_rollouts.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    md = ["Campaign plans (CasADi reference, experiments/results/plans) executed in the simulated "
          "cell (C MuJoCo) at their own mu; slip = tangential displacement of the box on the pads "
          f"after the squeeze-up; 'floor' = the same at mu_true = {mu_high:g} (mu-independent drift "
          "of MuJoCo's soft friction, jaxgrasp.sim.metrics); use = max |f_T| / (mu |f_N|) sensed "
          "during the motion (plan: <= mu*/mu = 0.9).", "",
          "| plan | t_e [s] | f_p(0) [N] | slip [mm] | floor [mm] | rot [deg] | track [mm] | use l/r | eps_l max/med [%] | eps_r max/med [%] | slip started [s] |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = "-" if r["slip_started_s"] is None else f"{r['slip_started_s']:.2f}"
        md.append(f"| {r['scenario']} {r['variant']} | {r['t_e']:.3f} | {r['f_p0']:.2f} | {r['slip_max_mm']:.2f} | "
                  f"{r['slip_max_mm_at_mu_high']:.2f} | {r['rot_slip_max_deg']:.3f} | {r['track_err_max_mm']:.2f} | "
                  f"{r['friction_use_max_l']:.2f} / {r['friction_use_max_r']:.2f} | "
                  f"{r['eps_l_max']:.1f} / {r['eps_l_med']:.2f} | {r['eps_r_max']:.1f} / {r['eps_r_med']:.2f} | {st} |")
    (out_dir / "campaign_rollouts.md").write_text("\n".join(md) + "\n")
    return out


def write_md(rec: dict, table: dict, path: Path) -> None:
    nom, mus = nominal_rows(_Scn(rec), table)
    L = [f"# {rec['scenario']} {rec['variant']}: slip against the true friction", "",
         f"Plan for mu = {rec['mu_plan']:.4f} (mu* = {rec['mu_star']:.4f}), t_e = {rec['t_e']:.3f} s, "
         f"f_p(0) = {rec['f_p0']:.2f} N, static requirement m g / (2 f_p(0)) = {rec['mu_static_required']:.4f}; "
         f"{rec['worlds']} worlds ({rec['backend']}, {rec['jax_backend']}), {rec['wall_s']:.1f} s wall.", "",
         "| mu_true | slip [mm] | rot [deg] | track [mm] | slip started [s] | use l/r | eps_l max/med [%] |",
         "|---|---|---|---|---|---|---|"]
    for i, mu in enumerate(mus):
        st = nom["slip_started_s"][i]
        drop = nom["dropped_s"][i] if "dropped_s" in nom else None
        if drop is not None:  # the slip figures of a dropped box measure its fall
            L.append(f"| {mu:.3f} | dropped at {drop:.2f} s | - | - | {'-' if st is None else f'{st:.2f}'} | - | - |")
            continue
        L.append(f"| {mu:.3f} | {nom['slip_max_mm'][i]:.3f} | {nom['rot_slip_max_deg'][i]:.3f} | "
                 f"{nom['track_err_max_mm'][i]:.3f} | {'-' if st is None else f'{st:.2f}'} | "
                 f"{nom['friction_use_max_l'][i]:.2f} / {nom['friction_use_max_r'][i]:.2f} | "
                 f"{nom['eps_l_max'][i]:.1f} / {nom['eps_l_med'][i]:.2f} |")
    path.write_text("\n".join(L) + "\n")


class _Scn:
    """mass and com_offset of the record (for :func:`nominal_rows`)."""

    def __init__(self, rec):
        self.mass = rec["mass_nominal"]
        self.com_offset = np.asarray(rec["com_offset_nominal"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--plan", default=None)
    ap.add_argument("--mu", default="0.2:0.7:11", help="'lo:hi:n' or 'a,b,c'")
    ap.add_argument("--mass", default=None, help="true box masses, kg ('a,b,c' or 'lo:hi:n')")
    ap.add_argument("--com-dx", default="0", help="offsets added to the scenario's e_x, m (a list that starts with a minus sign "
                    "needs the '=' form: --com-dx=-0.02,0,0.02)")
    ap.add_argument("--batch", type=int, default=64, help="MJX worlds per compiled chunk")
    ap.add_argument("--backend", choices=("mjx", "c"), default="mjx")
    ap.add_argument("--out-dir", default=str(HERE / "results"))
    ap.add_argument("--tag", default="", help="suffix of the output file names")
    ap.add_argument("--campaign", action="store_true")
    args = ap.parse_args(argv)
    out_dir = Path(args.out_dir)
    if args.campaign:
        print(run_campaign(out_dir))
        return 0
    p = Path(args.scenario)
    scn = arms.resolve_ik(load_scenario(p if p.exists() else bundled_path(args.scenario)))
    plan = campaign_plan(scn, args.variant, args.plan)
    mus = parse_range(args.mu)
    masses = parse_range(args.mass) if args.mass else np.array([float(scn.mass)])
    com0 = np.asarray(scn.com_offset, dtype=float)
    coms = [com0 + np.array([dx, 0.0]) for dx in parse_range(args.com_dx)]
    table, info = sweep_grid(scn, plan, mus, masses, coms, args.backend, args.batch)
    stem = f"robustness_mu_{scn.name}_{args.variant}" + (f"_{args.tag}" if args.tag else "")
    thr = ro.RolloutConfig().slip_threshold_mm
    rec = {"scenario": scn.name, "variant": args.variant, "mu_plan": float(scn.mu),
           "mu_star": float(scn.mu_star), "f_p0": float(plan.x[0, 1]), "t_e": float(plan.t_e),
           "mu_static_required": float(scn.mass) * GRAVITY / (2 * float(plan.x[0, 1])),
           "mass_nominal": float(scn.mass), "com_offset_nominal": com0.tolist(),
           "slip_threshold_mm": thr, "mu_grid": mus.tolist(), "mass_grid": masses.tolist(),
           "com_offset_grid": [c.tolist() for c in coms], **info, "metrics": table}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{stem}.json").write_text(json.dumps(rec, indent=2))
    write_md(rec, table, out_dir / f"{stem}.md")
    png = plot_sweep(scn, plan, mus, table, out_dir / f"{stem}.png", thr)
    nom, nmus = nominal_rows(scn, table)
    for i, mu in enumerate(nmus):
        print(f"  mu_true {mu:.3f}: slip {nom['slip_max_mm'][i]:.3f} mm, rot {nom['rot_slip_max_deg'][i]:.3f} deg, "
              f"slip started {nom['slip_started_s'][i]}")
    print(f"{info['backend']}: {info['worlds']} rollouts in {info['wall_s']:.1f} s -> {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

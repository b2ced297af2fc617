"""Price of robustness: t_e* of the robust plan against the width of the
uncertainty interval, with the nominal plan's t_e as the origin.

    python experiments/price_of_robustness.py [--scenarios 3D1,6D1] [--variant const]
        [--mu0 0.45] [--widths 0,0.05,0.1,0.2] [--mass-deltas 0.05,0.1,0.2] [--N 100]
        [--out-dir experiments/results]

For each scenario (mu set to ``--mu0``): the nominal plan; the robust plans for the mu
intervals [mu0 - w/2, mu0 + w/2] (one batch, R = 1 realisation each: mu_lo bounds the set,
jaxgrasp.model.uncertainty); for the mass intervals m (1 +- delta) at mu0 (one batch, R = 2); and for the
combined sets mu0 +- w/2, m (1 +- w), e_x +- 0.01 m (one batch, R = 4). Each robust batch is
one vmapped solve through one compiled program (batch.solve_ocp_batch). Every robust plan is
re-checked on the fine grid at the set's corners and 1000 seeded draws; beside it, the nominal
plan at the set's worst corner (mu_lo, m_hi) shows how much of the price that corner explains.
Writes price_of_robustness.{json,md,png} in ``--out-dir``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import arms, uncertainty as robust
from jaxgrasp.planning import planner, robust as robust_plan
from jaxgrasp.planning import batch
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.runtime.provenance import provenance
from jaxgrasp.model.scenario import load_scenario

HERE = Path(__file__).resolve().parent


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def family(scn, kind: str, width: float, mu0: float) -> robust.RobustSpec:
    """The uncertainty set of one point: ``kind`` 'mu' (width of the mu interval), 'mass'
    (relative half-width delta) or 'combined' (mu +- w/2, mass +- w, e_x +- 0.01 m)."""
    m = float(scn.mass)
    ex = float(np.asarray(scn.com_offset)[0])
    items = {"mu": [f"mu={_fmt(mu0 - width / 2)}:{_fmt(mu0 + width / 2)}"],
             "mass": [f"mass={_fmt(m * (1 - width))}:{_fmt(m * (1 + width))}"],
             "combined": [f"mu={_fmt(mu0 - width / 2)}:{_fmt(mu0 + width / 2)}",
                          f"mass={_fmt(m * (1 - width))}:{_fmt(m * (1 + width))}",
                          f"com_offset.0={_fmt(ex - 0.01)}:{_fmt(ex + 0.01)}"]}[kind]
    return robust.parse_spec(items, scn)


def solve_family(scn, opts: OCPOptions, specs: list[robust.RobustSpec]):
    """The robust plans of ``specs`` (equal corner counts) as one vmapped batch."""
    imposed = [robust.worst_vertices(s, scn) for s in specs]
    R = len(imposed[0])
    assert all(len(i) == R for i in imposed), "one batch needs one realisation count"
    anchors = batch.stack_scenarios([robust.anchor(s, scn).unlabelled() for s in specs])
    sets = jax.tree_util.tree_map(lambda *a: np.stack(a), *[robust.as_set(i, scn) for i in imposed])
    t0 = time.perf_counter()
    sol = jax.block_until_ready(batch.solve_ocp_batch(anchors, dataclasses.replace(opts, robust=R),
                                                        robust=sets))
    wall = time.perf_counter() - t0
    sol = jax.device_get(sol)
    return [jax.tree_util.tree_map(lambda a: a[i], sol) for i in range(len(specs))], wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="3D1,6D1")
    ap.add_argument("--variant", default="const", choices=("const", "vary"))
    ap.add_argument("--mu0", type=float, default=0.45)
    ap.add_argument("--widths", default="0,0.05,0.1,0.2")
    ap.add_argument("--mass-deltas", default="0.05,0.1,0.2")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--out-dir", type=Path, default=HERE / "results")
    a = ap.parse_args(argv)
    opts = OCPOptions(variant=a.variant, N=a.N)
    widths = [float(w) for w in a.widths.split(",")]
    deltas = [float(d) for d in a.mass_deltas.split(",")]
    rows = []
    for name in a.scenarios.split(","):
        base = arms.resolve_ik(load_scenario(name))
        scn = base.replace(mu=a.mu0)
        t0 = time.perf_counter()
        nom = jax.block_until_ready(planner.solve_ocp(scn, opts))
        t_nom = float(nom.t_e)
        print(f"{name} {a.variant}: nominal mu = {a.mu0}: t_e = {t_nom:.4f} s ({nom.status_enum.label}, "
              f"{time.perf_counter() - t0:.1f} s)", flush=True)
        rows.append(dict(scenario=name, variant=a.variant, kind="nominal", width=0.0, set={}, R=0,
                         t_e=t_nom, price_pct=0.0, f_p0=float(nom.x[0, 1]), objective=float(nom.objective),
                         status=nom.status_enum.label, worst_violation_N=None, t_e_worst_corner=t_nom))
        for kind, ws in (("mu", widths), ("mass", deltas), ("combined", [w for w in widths if w > 0])):
            specs = [family(scn, kind, w, a.mu0) for w in ws]
            sols, wall = solve_family(scn, opts, specs)
            print(f"  {kind}: {len(specs)} robust plans in one batch (R = {len(robust.worst_vertices(specs[0], scn))}),"
                  f" {wall:.1f} s", flush=True)
            for w, spec, sol in zip(ws, specs, sols):
                chk = robust_plan.check(scn, spec, sol.t_e, sol.x, sol.u, draws=a.draws, seed=0)
                lo_mu, hi_m = spec.interval("mu", scn)[0], spec.interval("mass", scn)[1]
                worst = jax.block_until_ready(planner.solve_ocp(scn.replace(mu=lo_mu, mass=hi_m), opts))
                t_e = float(sol.t_e)
                rows.append(dict(scenario=name, variant=a.variant, kind=kind, width=w, set=spec.to_json(),
                                 R=len(robust.worst_vertices(spec, scn)), t_e=t_e,
                                 price_pct=100 * (t_e / t_nom - 1), f_p0=float(sol.x[0, 1]),
                                 objective=float(sol.objective), status=sol.status_enum.label,
                                 worst_violation_N=chk.worst, worst_draw_violation_N=chk.worst_draw,
                                 t_e_worst_corner=float(worst.t_e)))
                print(f"    width {w:g}: t_e = {t_e:.4f} s (+{rows[-1]['price_pct']:.2f} %), f_p = "
                      f"{rows[-1]['f_p0']:.2f} N, {rows[-1]['status']}, worst violation {chk.worst:.3g} N "
                      f"over {len(chk.vertices)} corners + {chk.draws} draws; nominal at (mu_lo, m_hi): "
                      f"{float(worst.t_e):.4f} s", flush=True)
    a.out_dir.mkdir(parents=True, exist_ok=True)
    stem = a.out_dir / f"price_of_robustness_{a.variant}"
    (stem.with_suffix(".json")).write_text(json.dumps({"provenance": provenance(), "N": a.N, "mu0": a.mu0,
                                                        "draws": a.draws, "rows": rows}, indent=1))
    md = [f"# Price of robustness ({a.variant}, N = {a.N}, mu0 = {a.mu0})", "",
          "`python experiments/price_of_robustness.py` (jaxgrasp.planning.robust). t_e* of the robust plan, its "
          "increase over the nominal plan at mu0 (the scenario's mass and COM), f_p(0), the worst fine-grid "
          f"violation over the set's corners and {a.draws} seeded draws, and t_e* of the nominal plan at the "
          "set's worst corner (mu_lo, m_hi).", "",
          "| scenario | set | width | R | t_e* [s] | price [%] | f_p(0) [N] | J* | status | worst viol. [N] | t_e nominal at (mu_lo, m_hi) [s] |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        wv = "-" if r["worst_violation_N"] is None else f"{r['worst_violation_N']:.3g}"
        md.append(f"| {r['scenario']} | {r['kind']} | {r['width']:g} | {r['R']} | {r['t_e']:.4f} | "
                  f"{r['price_pct']:+.2f} | {r['f_p0']:.2f} | {r['objective']:.4g} | {r['status']} | {wv} | "
                  f"{r['t_e_worst_corner']:.4f} |")
    (stem.with_suffix(".md")).write_text("\n".join(md) + "\n")
    _plot(rows, stem.with_suffix(".png"))
    print("\n".join(md))
    return 0


def _plot(rows, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for name in sorted({r["scenario"] for r in rows}):
        nom = next(r for r in rows if r["scenario"] == name and r["kind"] == "nominal")
        for kind, mk in (("mu", "o-"), ("mass", "s--"), ("combined", "^:")):
            sel = [r for r in rows if r["scenario"] == name and r["kind"] == kind]
            if kind != "mu":
                sel = [nom] + sel
            w = [r["width"] for r in sel]
            ax[0].plot(w, [r["price_pct"] for r in sel], mk, label=f"{name} {kind}")
            ax[1].plot(w, [r["f_p0"] for r in sel], mk, label=f"{name} {kind}")
    ax[0].set_xlabel("interval width (mu: hi - lo; mass, combined: relative half-width)")
    ax[0].set_ylabel("t_e* / t_e,nominal - 1 [%]")
    ax[1].set_xlabel("interval width")
    ax[1].set_ylabel("f_p(0) [N]")
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(fontsize=7)
    fig.suptitle(f"Price of robustness ({rows[0]['variant']})")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

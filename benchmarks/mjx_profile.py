"""Where a vmapped MJX rollout's time goes, and what the constraint solver's settings buy.

    python -m benchmarks.mjx_profile [--scenario 3D1] [--batch 4096] [--seconds 1.0]
        [--solver 100:50:1e-10,10:10:1e-8,4:8:1e-6] [--out benchmarks/results/mjx_profile.json]

For each constraint-solver setting ``iterations:ls_iterations:tolerance`` (the first is the
reference, the cell's default :class:`jaxgrasp.sim.scene.SceneConfig`) the script times, on
the static squeeze of ``benchmarks/rollout_speed.py`` (same work per step as a motion), each
compiled apart from its run:

- ``rollout``: the whole vmapped rollout returning the metrics (:func:`jaxgrasp.sim.batch_metrics_fn`);
- ``physics``: ``mjx.step`` alone over the same number of simulation steps, vmapped over the
  same worlds from the squeezed pose (no controller, no feed-forward, no records);

and compares each setting's metrics with the reference setting's, world by world (largest
difference of the slip, the tracking error and the force-tracking error eps). A setting that
is faster but moves the metrics is no gain: the table says by how much it moves them.
Writes the JSON and a Markdown table beside it (same stem, .md). Meant for a GPU (leave
JAX_PLATFORMS unset); runs on the CPU too with a small ``--batch``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxgrasp  # noqa: F401  (float64)
from benchmarks.rollout_speed import machine
from jaxgrasp import sim as ro
from jaxgrasp.model import arms
from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.sim import backend_mjx, scene

HERE = Path(__file__).resolve().parent
COMPARED = ("slip_max_mm", "track_err_max_mm", "eps_l_max", "eps_r_max", "fN_err_max_l")
"""The metrics compared with the reference setting's (all finite on the static squeeze)."""


def _timed(f, args):
    t0 = time.perf_counter()
    comp = jax.jit(f).lower(*args).compile()
    c_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(comp(*args))
    return out, c_s, time.perf_counter() - t0


def _physics_only(scn, cfg, n_sim: int, B: int):
    """f(mu (B,)) -> final qpos (B, nq): ``n_sim`` bare ``mjx.step`` calls per world."""
    mjx = backend_mjx._mjx()
    model, _, mx0, dx0 = backend_mjx.mjx_setup(scn, cfg)

    def one(mu):
        fields = scene.box_param_fields(model, scn, mu, float(scn.mass), scn.com_offset, cfg.scene, xp=jnp)
        mx = mx0.replace(**fields)
        d = mjx.forward(mx, dx0)
        d = jax.lax.fori_loop(0, n_sim, lambda _, d: mjx.step(mx, d), d)
        return d.qpos

    return jax.vmap(one)


def run(name: str, B: int, seconds: float, settings: list[tuple[int, int, float]], on_row=None) -> dict:
    """The rows of every setting; ``on_row(out)`` after each (a run stopped by a time limit
    keeps what it measured)."""
    scn = arms.resolve_ik(load_scenario(bundled_path(name)))
    plan = ro.static_plan(24.0, 0.2)
    out: dict = {"scenario": name, "worlds": B, **machine(), "rows": []}
    mus = jnp.linspace(0.3, 0.7, B)
    ref_met = None
    for it, ls, tol in settings:
        sc = dataclasses.replace(ro.RolloutConfig().scene, iterations=it, ls_iterations=ls, tolerance=tol)
        cfg = ro.RolloutConfig(scene=sc, t_squeeze=max(seconds - 0.2, 0.2), t_after=0.0)
        n = cfg.n_steps(float(plan.t_e))
        sim_s = n * cfg.dt
        args = (mus, jnp.full(B, float(scn.mass)), jnp.broadcast_to(scn.com_offset, (B, 2)), plan)
        met, c_roll, r_roll = _timed(ro.batch_metrics_fn(scn, n, cfg=cfg), args)
        _, c_phys, r_phys = _timed(_physics_only(scn, cfg, n * cfg.substeps, B), (mus,))
        met = {k: np.asarray(getattr(met, k)) for k in COMPARED}
        row = {"iterations": it, "ls_iterations": ls, "tolerance": tol, "simulated_s": sim_s,
               "rollout_compile_s": c_roll, "rollout_run_s": r_roll,
               "world_sim_s_per_wall_s": B * sim_s / r_roll,
               "physics_compile_s": c_phys, "physics_run_s": r_phys,
               "physics_world_sim_s_per_wall_s": B * sim_s / r_phys,
               "all_finite": bool(all(np.all(np.isfinite(v)) for v in met.values())),
               "metric_max": {k: float(np.max(v)) for k, v in met.items()}}
        if ref_met is None:
            ref_met = met
        row["max_abs_diff_vs_reference"] = {k: float(np.max(np.abs(met[k] - ref_met[k]))) for k in COMPARED}
        out["rows"].append(row)
        print(json.dumps(row), flush=True)
        if on_row is not None:
            on_row(out)
    return out


def write_md(res: dict, path: Path) -> None:
    head = (f"MJX profile, {res['scenario']} cell, static squeeze, {res['worlds']} worlds; {res['machine']}, "
            f"jax {res['jax']} on {res['jax_backend']} ({res['device']}).")
    L = [head, "",
         ("| iterations / ls / tol | rollout compile [s] | rollout run [s] | world-sim-s / wall-s | "
         "physics only run [s] | physics world-sim-s / wall-s | max diff vs first row: "
         + ", ".join(COMPARED) + " |"), "|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        d = ", ".join(f"{r['max_abs_diff_vs_reference'][k]:.3g}" for k in COMPARED)
        L.append(f"| {r['iterations']} / {r['ls_iterations']} / {r['tolerance']:g} | {r['rollout_compile_s']:.1f} | "
                 f"{r['rollout_run_s']:.2f} | {r['world_sim_s_per_wall_s']:.0f} | {r['physics_run_s']:.2f} | "
                 f"{r['physics_world_sim_s_per_wall_s']:.0f} | {d} |")
    path.write_text("\n".join(L) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--solver", default="100:50:1e-10,10:10:1e-8,4:8:1e-6",
                    help="comma-separated iterations:ls_iterations:tolerance; the first is the reference")
    ap.add_argument("--out", default=str(HERE / "results" / "mjx_profile.json"))
    a = ap.parse_args(argv)
    settings = []
    for item in a.solver.split(","):
        it, ls, tol = item.split(":")
        settings.append((int(it), int(ls), float(tol)))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save(res):
        out.write_text(json.dumps(res, indent=1))
        write_md(res, out.with_suffix(".md"))

    save(run(a.scenario, a.batch, a.seconds, settings, on_row=save))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Rollout speed: simulated seconds per wall second, C MuJoCo and MJX (1 world, vmapped).

    python benchmarks/rollout_speed.py [--scenario 3D1] [--seconds 1.0] [--batch 8,64]
        [--skip-c] [--skip-mjx1] [--repeats 3] [--out benchmarks/results/rollout_speed.json]

On a GPU machine (leave JAX_PLATFORMS unset; jax picks the GPU)::

    python benchmarks/rollout_speed.py --batch 1024,4096 --seconds 1.0 \
        --out benchmarks/results/rollout_speed_gpu.json

The cell is the scenario's (jaxgrasp.sim.scene: 1 ms simulation steps), the controller the
admittance of jaxgrasp.sim.admittance at 500 Hz. The rollout is a static squeeze (the same work
per step as a motion: contacts, sensors, controller, feed-forward) of ``--seconds``
simulated seconds, starting the squeeze-up at once. Compilation and execution are timed
separately (``jax.jit(...).lower(...).compile()``, then a blocked call), as are the C back
end's first call (it compiles the jitted parts) and repeats (the fastest is reported). The C
back end runs with each controller (``controller="numpy"``, its default, and ``"jax"``), and
beside it a bare ``mujoco.mj_step`` loop of the same cell in the same run: as many steps from
the rollout's last pose (the box squeezed, the pad contacts active), at rest, the servos
holding that pose, once right after each repeat of a C rollout; the C rows' ``vs_bare`` is
their fastest rate over the bare loop's fastest, ``vs_bare_pairs`` the median over the
repeats of the ratio within each (rollout, bare loop) pair, the steadier figure where other
jobs load the machine. The C rows also give the loop's CPU time (``time.thread_time``).
MJX batches return only the metrics (:func:`jaxgrasp.sim.batch_metrics_fn`), as the robustness
study does. Writes the JSON and a Markdown table next to it (same stem, .md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import jaxgrasp  # noqa: F401  (float64)
from jaxgrasp.model import arms
from jaxgrasp import sim as ro
from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.sim import backend_c
from jaxgrasp.sim.start import placed_cell

HERE = Path(__file__).resolve().parent


def machine() -> dict:
    dev = jax.devices()[0]
    return {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "jax_backend": jax.default_backend(), "device": getattr(dev, "device_kind", str(dev)),
            "jax": jax.__version__}


def _c_rollout(scn, plan, cfg, controller: str, cpu: bool):
    """One C back-end rollout; with ``cpu`` its ``wall_s`` is the loop's thread CPU time."""
    clock = backend_c.time.perf_counter
    if cpu:
        backend_c.time.perf_counter = time.thread_time
    try:
        return ro.rollout(scn, plan, cfg=cfg, controller=controller, keep_qpos=True)
    finally:
        backend_c.time.perf_counter = clock


def bare_mj_step(scn, cfg, qpos_end, steps: int, repeats: int) -> dict:
    """Fastest of ``repeats`` loops of ``steps`` bare ``mj_step`` calls of the cell from the
    pose ``qpos_end`` at rest (servos holding it): wall and thread CPU seconds, contacts."""
    model, idx, data = placed_cell(scn, cfg)
    best_w = best_c = float("inf")
    for _ in range(repeats):
        data.qpos[:] = qpos_end
        data.qvel[:] = 0.0
        data.ctrl[idx.actuator.ravel()] = qpos_end[idx.qpos_arm.ravel()]
        mujoco.mj_forward(model, data)
        ncon = int(data.ncon)
        w0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best_c = min(best_c, time.thread_time() - c0)
        best_w = min(best_w, time.perf_counter() - w0)
    return {"run_s": best_w, "cpu_s": best_c, "contacts_at_start": ncon, "contacts_at_end": int(data.ncon)}


def bench(name: str, seconds: float, batches: list[int], skip_c: bool = False,
          skip_mjx1: bool = False, on_row=None, repeats: int = 3) -> dict:
    """Time the back ends; ``on_row(out)`` after each measured row (a run stopped by a time
    limit keeps what it measured)."""
    scn = arms.resolve_ik(load_scenario(bundled_path(name)))
    cfg = ro.RolloutConfig(t_squeeze=max(seconds - 0.2, 0.2), t_after=0.0)
    plan = ro.static_plan(24.0, 0.2)
    n = cfg.n_steps(float(plan.t_e))
    sim_s = n * cfg.dt
    out: dict = {"scenario": name, "control_steps": n, "sim_steps": n * cfg.substeps,
                 "simulated_s": sim_s, **machine(), "rows": []}

    if not skip_c:
        # C MuJoCo: the first call compiles the jitted parts; then each repeat runs the rollout
        # and, right after it, the bare mj_step loop (a shared machine's load changes between
        # repeats: a ratio is taken within a pair, and the fastest of each is reported too)
        c_rows, bare_runs, qpos_end = [], [], None
        for controller in ("numpy", "jax"):
            t0 = time.perf_counter()
            r0 = ro.rollout(scn, plan, cfg=cfg, controller=controller, keep_qpos=True)
            first = time.perf_counter() - t0
            qpos_end = r0.qpos[-1] if qpos_end is None else qpos_end
            walls, cpus, pairs, pairs_cpu = [], [], [], []
            for _ in range(repeats):
                walls.append(ro.rollout(scn, plan, cfg=cfg, controller=controller, keep_qpos=True).wall_s)
                cpus.append(_c_rollout(scn, plan, cfg, controller, cpu=True).wall_s)
                b = bare_mj_step(scn, cfg, qpos_end, n * cfg.substeps, 1)
                bare_runs.append(b)
                pairs.append(b["run_s"] / walls[-1])
                pairs_cpu.append(b["cpu_s"] / cpus[-1])
            run_s = min(walls)
            c_rows.append({"backend": f"C MuJoCo ({controller} controller)", "worlds": 1,
                           "compile_s": first - r0.wall_s, "run_s": run_s, "cpu_s": min(cpus),
                           "sim_s_per_wall_s": sim_s / run_s, "world_sim_s_per_wall_s": sim_s / run_s,
                           "vs_bare_pairs": float(np.median(pairs)),
                           "vs_bare_cpu_pairs": float(np.median(pairs_cpu))})
        bare = {"run_s": min(b["run_s"] for b in bare_runs), "cpu_s": min(b["cpu_s"] for b in bare_runs),
                "contacts_at_start": bare_runs[-1]["contacts_at_start"],
                "contacts_at_end": bare_runs[-1]["contacts_at_end"]}
        bare_row = {"backend": "bare mj_step", "worlds": 1, "compile_s": 0.0, **bare,
                    "sim_s_per_wall_s": sim_s / bare["run_s"], "world_sim_s_per_wall_s": sim_s / bare["run_s"]}
        for r in c_rows:
            r["vs_bare"] = bare["run_s"] / r["run_s"]
            r["vs_bare_cpu"] = bare["cpu_s"] / r["cpu_s"]
        for r in c_rows + [bare_row]:
            out["rows"].append(r)
            print(r, flush=True)
        if on_row is not None:
            on_row(out)

    args1 = (jnp.asarray(float(scn.mu)), jnp.asarray(float(scn.mass)), jnp.asarray(scn.com_offset), plan)
    if not skip_mjx1:
        run = ro.make_rollout_mjx(scn, n, cfg)
        t0 = time.perf_counter()
        comp = jax.jit(run).lower(*args1).compile()
        c_s = time.perf_counter() - t0
        jax.block_until_ready(comp(*args1))          # warm-up (allocations)
        t0 = time.perf_counter()
        jax.block_until_ready(comp(*args1))
        r_s = time.perf_counter() - t0
        out["rows"].append({"backend": "MJX", "worlds": 1, "compile_s": c_s, "run_s": r_s,
                            "sim_s_per_wall_s": sim_s / r_s, "world_sim_s_per_wall_s": sim_s / r_s})
        print(out["rows"][-1], flush=True)
        if on_row is not None:
            on_row(out)

    for B in batches:
        f = ro.batch_metrics_fn(scn, n, cfg=cfg)
        mus = jnp.linspace(0.3, 0.7, B)
        bargs = (mus, jnp.full(B, float(scn.mass)), jnp.broadcast_to(scn.com_offset, (B, 2)), plan)
        t0 = time.perf_counter()
        comp = f.lower(*bargs).compile()
        c_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        met = jax.block_until_ready(comp(*bargs))
        r_s = time.perf_counter() - t0
        ok = bool(np.all(np.isfinite(np.asarray(met.slip_max_mm))))
        out["rows"].append({"backend": "MJX vmap", "worlds": B, "compile_s": c_s, "run_s": r_s,
                            "sim_s_per_wall_s": sim_s / r_s, "world_sim_s_per_wall_s": B * sim_s / r_s,
                            "all_finite": ok})
        print(out["rows"][-1], flush=True)
        if on_row is not None:
            on_row(out)
    return out


def write_md(res: dict, path: Path) -> None:
    L = [f"Rollout speed, {res['scenario']} cell, {res['simulated_s']:.2f} simulated s "
         f"({res['sim_steps']} steps of 1 ms, 500 Hz control); {res['machine']}, jax "
         f"{res['jax']} on {res['jax_backend']} ({res['device']}).", "",
         "| back end | worlds | compile [s] | run [s] | sim-s / wall-s (batch) | world-sim-s / wall-s "
         "| CPU [s] | vs bare mj_step (wall / CPU) | median of the pairs (wall / CPU) |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        cpu = f"{r['cpu_s']:.3f}" if "cpu_s" in r else "-"
        vs = f"{r['vs_bare']:.2f} / {r['vs_bare_cpu']:.2f}" if "vs_bare" in r else "-"
        vp = f"{r['vs_bare_pairs']:.2f} / {r['vs_bare_cpu_pairs']:.2f}" if "vs_bare_pairs" in r else "-"
        L.append(f"| {r['backend']} | {r['worlds']} | {r['compile_s']:.1f} | {r['run_s']:.3f} | "
                 f"{r['sim_s_per_wall_s']:.3g} | {r['world_sim_s_per_wall_s']:.3g} | {cpu} | {vs} | {vp} |")
    path.write_text("\n".join(L) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="3D1")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--batch", default="8,64", help="comma-separated MJX batch sizes")
    ap.add_argument("--skip-c", action="store_true")
    ap.add_argument("--skip-mjx1", action="store_true")
    ap.add_argument("--repeats", type=int, default=3, help="C back-end repeats (the fastest is reported)")
    ap.add_argument("--out", default=str(HERE / "results" / "rollout_speed.json"))
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batch.split(",") if b.strip()]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save(res):
        out.write_text(json.dumps(res, indent=2))
        write_md(res, out.with_suffix(".md"))

    res = bench(args.scenario, args.seconds, batches, args.skip_c, args.skip_mjx1, on_row=save,
                repeats=args.repeats)
    save(res)
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

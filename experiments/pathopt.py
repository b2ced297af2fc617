"""Path optimisation through the differentiable solve (issue 15, the paper's future work).

    python experiments/pathopt.py SCENARIO [--variant const] [--steps 30] [--lr 0.005] [--N 40]
        [--points 2] [--out DIR]

The interior control points of r(s) and theta(s) move (the first two and the last two of
each stay: they fix the end poses and the path's first derivatives there) to minimise t_e*,
by gradients of the implicit derivative of the optimum (:mod:`jaxgrasp.sensitivity`) with
optax's Adam, each solve warm-started from the previous plan. Reachability is kept by a
penalty on the IK singularity margin sigma_min(J) (below ``SIGMA_FLOOR``) and on the joints'
travel from their start (beyond ``TRAVEL_MAX``, the branch check's limit being pi); every
accepted path is re-checked by :func:`jaxgrasp.arms.resolve_ik`, and the run stops with the
check's message if the IK branch would switch or the path becomes singular.

Writes into ``--out`` (default ``runs/pathopt-NAME``): ``NAME-opt.toml`` (the optimised
scenario), ``history.json`` (t_e, penalty and gradient norm per step), ``path.png`` (the path
before and after in 3D, and the t_e history).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxgrasp  # noqa: F401  (x64)
from jaxgrasp import arms, bspline, kinematics, sensitivity
from jaxgrasp.generate import write_scenario
from jaxgrasp.problem import OCPOptions
from jaxgrasp.scenario import Scenario, ScenarioError, bundled_path, load_scenario
from jaxgrasp.solver import SolverConfig, Status

SIGMA_FLOOR = 0.05
"""m/rad: sigma_min(J) below this is penalised (5x the path check's singularity threshold)."""
TRAVEL_MAX = 0.8 * np.pi
"""rad: joint travel from the start beyond this is penalised (the branch check refuses pi)."""
PENALTY_WEIGHT = 100.0
"""s per (m/rad)^2 or rad^2 of the margin's shortfall: large beside t_e's own slopes."""
PENALTY_GRID = 101
"""Values of s the reachability penalty is evaluated at."""


def interior(scn: Scenario) -> jax.Array:
    """The movable control points: rows 2..n-3 of position and euler_xyz, (2, n-4, 3)."""
    n = scn.n_ctrl
    if n < 5:
        raise ValueError(f"{scn.source}: {n} control points: no interior point to move (needs >= 5)")
    return jnp.stack([scn.position[2:n - 2], scn.euler_xyz[2:n - 2]])


def with_interior(scn: Scenario, theta) -> Scenario:
    """``scn`` with its movable control points set to ``theta`` (see :func:`interior`)."""
    n = scn.n_ctrl
    return dataclasses.replace(scn, position=scn.position.at[2:n - 2].set(theta[0]),
                               euler_xyz=scn.euler_xyz.at[2:n - 2].set(theta[1]))


def reach_penalty(scn: Scenario) -> jax.Array:
    """Penalty on the IK singularity margin and the joints' travel along the path (0 when the
    path keeps sigma_min(J) >= SIGMA_FLOOR and every joint within TRAVEL_MAX of its start)."""
    s = jnp.linspace(0.0, 1.0, PENALTY_GRID)
    ql, qr = arms.joint_path(scn, s)
    total = 0.0
    for q in (ql, qr):
        sig = kinematics.sigma_min(kinematics.jacobian(q))
        travel = jnp.abs(q - q[:1])
        total = total + jnp.sum(jax.nn.relu(SIGMA_FLOOR - sig) ** 2) + jnp.sum(jax.nn.relu(travel - TRAVEL_MAX) ** 2)
    return PENALTY_WEIGHT * total


@functools.lru_cache(maxsize=None)
def make_step(opts: OCPOptions, cfg: SolverConfig):
    """The jitted (theta, scn, warm) -> (t_e, penalty, gradient, new point, status)."""
    def run(theta, scn, warm):
        point = sensitivity.solve_point(with_interior(scn, theta), opts, cfg, warm)

        def objective(th):
            s = with_interior(scn, th)
            t_e = sensitivity.outputs_at(s, point, opts).t_e
            pen = reach_penalty(s)
            return t_e + pen, (t_e, pen)

        (_, (t_e, pen)), g = jax.value_and_grad(objective, has_aux=True)(theta)
        return t_e, pen, g, point

    return jax.jit(run)


_first_solve = jax.jit(sensitivity.solve_point, static_argnums=1)


def optimise(scn: Scenario, opts: OCPOptions, steps: int = 30, lr: float = 5e-3,
             cfg: SolverConfig = SolverConfig(), log=print):
    """Adam on the interior control points; returns (optimised scenario, history list).

    Stops early (with the reason in the last history entry) when a solve fails or the path
    check refuses a new path (branch switch, singularity, reach)."""
    scn = arms.ensure_ik(scn)
    base = scn.unlabelled()
    step = make_step(opts, cfg)
    theta = interior(scn)
    opt = optax.adam(lr)
    state = opt.init(theta)
    warm = _first_solve(base, opts, cfg)
    history = []
    best = (np.inf, scn)
    for k in range(steps + 1):
        t0 = time.perf_counter()
        t_e, pen, g, point = jax.device_get(step(theta, base, warm))
        status = Status(int(point.status))
        entry = {"step": k, "t_e": float(t_e), "penalty": float(pen), "grad_norm": float(np.linalg.norm(g)),
                 "status": status.label, "seconds": time.perf_counter() - t0}
        history.append(entry)
        bar = "#" * int(20 * (k + 1) / (steps + 1))
        log(f"[{bar:<20s}] step {k:3d}/{steps}  t_e {float(t_e):.5f} s  penalty {float(pen):.2e}  "
            f"|grad| {entry['grad_norm']:.2e}  {status.label}")
        if status != Status.CONVERGED:
            entry["stop"] = f"solve did not converge ({status.message})"
            break
        current = dataclasses.replace(scn, position=jnp.asarray(with_interior(base, theta).position),
                                      euler_xyz=jnp.asarray(with_interior(base, theta).euler_xyz))
        if float(t_e) + float(pen) < best[0]:
            best = (float(t_e) + float(pen), current)
        if k == steps:
            break
        warm = point
        upd, state = opt.update(jnp.asarray(g), state, theta)
        cand = optax.apply_updates(theta, upd)
        try:
            checked = arms.resolve_ik(dataclasses.replace(scn, position=with_interior(base, cand).position,
                                                          euler_xyz=with_interior(base, cand).euler_xyz))
        except ScenarioError as exc:
            entry["stop"] = f"the next path fails the IK check, stopping: {exc.reason}"
            log(entry["stop"])
            break
        if not (np.array_equal(np.asarray(checked.ik_branch), np.asarray(scn.ik_branch))
                and np.allclose(np.asarray(checked.ik_wrap), np.asarray(scn.ik_wrap))):
            entry["stop"] = (f"the next path would switch the IK branch (from {np.asarray(scn.ik_branch).tolist()} "
                             f"to {np.asarray(checked.ik_branch).tolist()}), stopping")
            log(entry["stop"])
            break
        theta = cand
    return best[1], history


def _plot(before: Scenario, after: Scenario, history, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    s = np.linspace(0, 1, 400)
    for scn, label in ((before, "before"), (after, "after")):
        r = np.asarray(bspline.evaluate(scn.position, jnp.asarray(s), scn.degree, nderiv=0)[:, 0, :])
        ax.plot(r[:, 0], r[:, 1], r[:, 2], label=label)
        P = np.asarray(scn.position)
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=8)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="COM path r(s)")
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot([h["step"] for h in history], [h["t_e"] for h in history], "o-")
    ax2.set(xlabel="step", ylabel="t_e* [s]", title="optimal time per step")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--variant", choices=("const", "vary"), default="const")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--lr", type=float, default=5e-3, help="Adam step (m for positions, rad for angles)")
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--points", type=int, default=2)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    try:
        scn = arms.resolve_ik(load_scenario(bundled_path(a.scenario)))
        opts = OCPOptions(variant=a.variant, N=a.N, constraint_points=a.points)
        interior(scn)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = a.out or Path("runs") / f"pathopt-{scn.name}"
    out.mkdir(parents=True, exist_ok=True)
    best, history = optimise(scn, opts, a.steps, a.lr, log=lambda m: print(m, file=sys.stderr, flush=True))
    best = dataclasses.replace(best, name=f"{scn.name}-opt")
    toml = write_scenario(best, out / f"{scn.name}-opt.toml")
    t0, t1 = history[0]["t_e"], min(h["t_e"] for h in history if h["status"] == "converged")
    (out / "history.json").write_text(json.dumps({"scenario": scn.name, "variant": a.variant, "N": a.N,
                                                  "constraint_points": a.points, "lr": a.lr,
                                                  "t_e_start": t0, "t_e_best": t1, "history": history}, indent=1))
    _plot(scn, best, history, out / "path.png")
    print(f"{scn.name}: t_e* {t0:.5f} s -> {t1:.5f} s ({100 * (t1 - t0) / t0:+.2f} %); wrote {toml}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Path optimisation through the differentiable solve (the paper's stated future work).

    python -m jaxgrasp.pathopt SCENARIO [--steps K] [--out DIR] [--variant const|vary]
        [--objective t_e|J] [--optimiser lbfgs|adam] [--lr STEP] [--N 40] [--points 2] [--node-only]

The interior control points of r(s) and theta(s) move (the first two and the last two of each
stay: they fix the end poses and the path's first derivatives there) to minimise t_e* (or J*),
by its gradient from the implicit derivative of the optimum (:mod:`jaxgrasp.planning.sensitivity`). Each
path is solved twice through the planner's stored solver program (no program of its own to
compile): warm-started from the previous plan (its t_e, node states and jerks as the primal
guess) and from the set-up's guess; the lower converged objective is taken. The OCP is not
convex: on 3D1 at N = 10 a warm start from a neighbouring path reached a local optimum 23 %
slower than the set-up's guess did (``benchmarks/results/pathopt.md``). Reachability is kept by a penalty
(:func:`reach_penalty`) on the IK singularity margin sigma_min(J) and on the joint range, and on
the joints' travel from their start (the branch check's guard); every accepted path is
re-checked by :func:`jaxgrasp.model.arms.resolve_ik`, and the run stops with the check's message if
the IK branch would switch or the path leaves the reachable set.

The optimiser is L-BFGS (optax's ``scale_by_lbfgs`` direction, its step capped at ``max_step``,
Armijo backtracking on the re-solves): the default because its decrease is monotone and it did
best overall in 8 steps at N = 40 (3D1: -9.4 % against Adam's -5.8 % at 5 mm and -1.0 % at 1 mm;
6D1: -3.0 % against -3.5 % and -0.8 %), while Adam's sign-like steps can land on a slower local
optimum (3D1, N = 10, 2 mm: +22 % in one step); ``benchmarks/results/pathopt.md``, "optimiser".
``--optimiser adam`` runs Adam.

Writes into ``--out`` (default ``runs/pathopt-NAME``): ``NAME-opt.toml`` (the optimised
scenario, in the scenario format), ``history.json`` (t_e, J, penalty, gradient norm and status
per step, the stop reason), ``path.png`` (the path before and after in 3D, and the t_e history).
Exit 0 when the start path was solved, 1 when it was not, 2 for bad input.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxgrasp.model import arms, kinematics
from jaxgrasp.planning import planner, sensitivity
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import Scenario, ScenarioError
from jaxgrasp.nlp import SolverConfig, Status
from jaxgrasp.planning.warm_start import InitialGuess

SIGMA_FLOOR = 0.05
"""m/rad: sigma_min(J) below this is penalised (5x the path check's singularity threshold)."""
TRAVEL_MAX = 0.8 * np.pi
"""rad: joint travel from the start beyond this is penalised (the branch check refuses pi)."""
JOINT_LIMIT = np.array([2.0, 2.0, 1.0, 2.0, 2.0, 2.0]) * np.pi
"""rad: the UR10e joint range |q_i| <= this (the project's URDF, jaxgrasp/model/description/)."""
JOINT_MARGIN = 0.2
"""rad: joint angles within this of their limit are penalised."""
PENALTY_WEIGHT = 100.0
"""s per (m/rad)^2 or rad^2 of shortfall: large beside t_e's own slopes (~1 s/m)."""
PENALTY_GRID = 101
"""Values of s the reachability penalty is evaluated at."""
ARMIJO = 1e-4
"""Sufficient-decrease constant of the line search (the usual one)."""
MAX_BACKTRACK = 6
"""Halvings of the L-BFGS step before the line search gives up (a 1/64 step)."""
FIGURE_OF = {"t_e": "t_e", "J": "objective"}
"""The ``--objective`` names and the :class:`~jaxgrasp.planning.sensitivity.DiffPlan` figure each takes."""


@dataclasses.dataclass(frozen=True)
class PathOptConfig:
    """What the path optimisation minimises and how."""

    steps: int = 20
    """Accepted steps at most."""
    objective: str = "t_e"
    """"t_e" (t_e*, s) or "J" (J*)."""
    optimiser: str = "lbfgs"
    """"lbfgs" (L-BFGS with Armijo backtracking) or "adam"."""
    lr: float = 5e-3
    """Adam's step (m for positions, rad for angles); L-BFGS's first step is scaled to it too."""
    memory: int = 10
    """L-BFGS memory (pairs of steps and gradient changes)."""
    max_step: float = 0.02
    """Longest L-BFGS step (Euclidean norm over the moved coordinates, m and rad): t_e*(path) has
    kinks where the active set changes, and curvature pairs across one ask for steps far beyond
    where the model holds (on 3D1 at N = 10 an uncapped second step was 30x too long)."""

    def __post_init__(self):
        if self.objective not in FIGURE_OF:
            raise ValueError(f"objective = {self.objective!r}: expected one of {', '.join(FIGURE_OF)}")
        if self.optimiser not in ("lbfgs", "adam"):
            raise ValueError(f"optimiser = {self.optimiser!r}: expected lbfgs or adam")
        if self.steps < 0:
            raise ValueError(f"steps = {self.steps}: expected >= 0")
        if not self.lr > 0:
            raise ValueError(f"lr = {self.lr}: expected > 0")
        if not self.max_step > 0:
            raise ValueError(f"max_step = {self.max_step}: expected > 0")


@dataclasses.dataclass(frozen=True)
class PathOptResult:
    """The best path found and how the run went."""

    scenario: Scenario
    """The optimised scenario (the best accepted path; IK branches as at the start)."""
    history: list[dict[str, Any]]
    """One entry per solve: step, t_e, objective, penalty, grad_norm, status, accepted, seconds."""
    stop: str
    """Why the run ended."""

    @property
    def t_e_start(self) -> float:
        return self.history[0]["t_e"]

    @property
    def best(self) -> dict[str, Any]:
        """The history entry of the returned path (the accepted one of least objective + penalty)."""
        return min((h for h in self.history if h["accepted"]), key=lambda h: h["value"])

    @property
    def t_e_best(self) -> float:
        return self.best["t_e"]


def interior(scn: Scenario) -> jax.Array:
    """The movable control points: rows 2..n-3 of position and euler_xyz, (2, n-4, 3)."""
    n = scn.n_ctrl
    if n < 5:
        raise ValueError(f"{scn.source}: path.position has {n} control points: no interior point to move "
                         "(needs >= 5: two at each end fix the end pose and its first derivative)")
    return jnp.stack([scn.position[2:n - 2], scn.euler_xyz[2:n - 2]])


def with_interior(scn: Scenario, theta: jax.Array) -> Scenario:
    """``scn`` with its movable control points set to ``theta`` (see :func:`interior`)."""
    n = scn.n_ctrl
    return dataclasses.replace(scn, position=jnp.asarray(scn.position).at[2:n - 2].set(theta[0]),
                               euler_xyz=jnp.asarray(scn.euler_xyz).at[2:n - 2].set(theta[1]))


def reach_penalty(scn: Scenario) -> jax.Array:
    """Penalty on the IK singularity margin, the joint range and the joints' travel along the
    path (0 when sigma_min(J) >= SIGMA_FLOOR, |q_i| <= JOINT_LIMIT_i - JOINT_MARGIN and every
    joint stays within TRAVEL_MAX of its start)."""
    s = jnp.linspace(0.0, 1.0, PENALTY_GRID)
    total = jnp.zeros(())
    for q in arms.joint_path(scn, s):
        sig = kinematics.sigma_min(kinematics.jacobian(q))
        total = (total + jnp.sum(jax.nn.relu(SIGMA_FLOOR - sig) ** 2)
                 + jnp.sum(jax.nn.relu(jnp.abs(q) - (JOINT_LIMIT - JOINT_MARGIN)) ** 2)
                 + jnp.sum(jax.nn.relu(jnp.abs(q - q[:1]) - TRAVEL_MAX) ** 2))
    return PENALTY_WEIGHT * total


@functools.lru_cache(maxsize=None)
def gradient_program(opts: OCPOptions, figure: str):
    """The jitted (theta, scn, point) -> (figure + penalty, (t_e, J, penalty), gradient) at a
    solved ``point`` of the path ``theta``: the implicit derivative of the optimum (the solve itself
    runs through the planner's stored solver program, shared with every other solve)."""
    def run(theta, scn, point):
        def total(th):
            s = with_interior(scn, th)
            out = sensitivity.outputs_at(s, point, opts)
            pen = reach_penalty(s)
            return getattr(out, figure) + pen, (out.t_e, out.objective, pen)

        (val, aux), g = jax.value_and_grad(total, has_aux=True)(theta)
        return val, aux, g

    return jax.jit(run)


def _guess_of(sol) -> InitialGuess:
    """The previous plan as the next solve's primal start (SI; the bound's fields unused)."""
    nan = float("nan")
    return InitialGuess(t_e=float(sol.t_e), x=np.asarray(sol.x)[:, :6], u=np.asarray(sol.u), t_bound=nan,
                        width=nan, stretch=nan)


def _branch_problem(scn: Scenario, base: Scenario, theta) -> str | None:
    """None if the path of ``theta`` passes the IK check on the branches of ``scn``, else why not."""
    cand = dataclasses.replace(scn, position=with_interior(base, theta).position,
                               euler_xyz=with_interior(base, theta).euler_xyz)
    try:
        checked = arms.resolve_ik(cand)
    except ScenarioError as exc:
        return f"the next path fails the IK check: {exc.reason}"
    if not (np.array_equal(np.asarray(checked.ik_branch), np.asarray(scn.ik_branch))
            and np.allclose(np.asarray(checked.ik_wrap), np.asarray(scn.ik_wrap))):
        return (f"the next path would switch the IK branch (from {np.asarray(scn.ik_branch).tolist()} to "
                f"{np.asarray(checked.ik_branch).tolist()})")
    return None


def _bar(k: int, total: int, text: str) -> str:
    w = 20
    n = int(round(w * k / max(total, 1)))
    return f"[{'#' * n}{'.' * (w - n)}] {k:3d}/{total} {text}"


def _trials(opt, state, config: PathOptConfig, theta, g, k: int):
    """(the step's candidate points, in order; the directional derivative along the L-BFGS
    direction; the optimiser state): Adam's one update, or L-BFGS's backtracking points."""
    upd, state = opt.update(g, state, theta)
    if config.optimiser == "adam":
        return [optax.apply_updates(theta, upd)], 0.0, state
    d = -upd
    if k > 1 and float(jnp.vdot(g, d)) >= 0.0:
        # negative curvature in the pairs (a kink crossed): steepest descent, memory cleared
        d, state = -g, opt.init(theta)
        _, state = opt.update(g, state, theta)
    norm = float(jnp.linalg.norm(d)) + 1e-300
    if k == 1 or norm > config.max_step:  # the first step has no curvature yet: length lr
        d = d * ((config.lr if k == 1 else config.max_step) / norm)
    return [theta + 0.5 ** i * d for i in range(MAX_BACKTRACK + 1)], float(jnp.vdot(g, d)), state


def optimise(scn: Scenario, opts: OCPOptions, config: PathOptConfig = PathOptConfig(),
             cfg: SolverConfig = SolverConfig(), log: Callable[[str], None] = print) -> PathOptResult:
    """Minimise t_e* (or J*) plus the reachability penalty over the interior control points.

    Stops when ``config.steps`` steps were accepted, when a solve fails, when the line search
    finds no decrease, or when the path check refuses a new path (branch switch, singularity,
    reach): the reason is the result's ``stop``. The best accepted path is returned."""
    scn = arms.ensure_ik(scn)
    sensitivity.check_options(opts)
    base = scn.unlabelled()
    grad = gradient_program(opts, FIGURE_OF[config.objective])
    theta = interior(scn)
    opt = (optax.adam(config.lr) if config.optimiser == "adam"
           else optax.scale_by_lbfgs(memory_size=config.memory))
    state = opt.init(theta)
    history: list[dict[str, Any]] = []

    def evaluate(th, warm, k):
        t0 = time.perf_counter()
        cand = dataclasses.replace(scn, position=with_interior(base, th).position,
                                   euler_xyz=with_interior(base, th).euler_xyz)
        sol = planner.solve_ocp(cand, opts, cfg)
        start = "set-up"
        if warm is not None:
            # from the previous plan too: of the two local optima the lower converged objective
            ws = planner.solve_ocp(cand, opts, cfg, guess=_guess_of(warm))
            if ws.converged and (not sol.converged or float(ws.objective) <= float(sol.objective)):
                sol, start = ws, "previous plan"
        status = Status(int(sol.status))
        val, (t_e, J, pen), g = jax.device_get(grad(th, base, sensitivity.plan_point(sol)))
        h = {"step": k, "t_e": float(t_e), "objective": float(J), "penalty": float(pen),
             "value": float(val), "grad_norm": float(np.linalg.norm(g)), "status": status.label,
             "start": start, "accepted": False, "seconds": time.perf_counter() - t0}
        history.append(h)
        return h, jnp.asarray(g), sol, status

    cur, g, point, status = evaluate(theta, None, 0)
    log(_bar(0, config.steps, f"t_e {cur['t_e']:.5f} s  J {cur['objective']:.6g}  penalty {cur['penalty']:.1e}  "
                              f"{status.label}"))
    if status != Status.CONVERGED:
        return PathOptResult(scn, history, f"the start path did not solve ({status.message})")
    cur["accepted"] = True
    best_val, best_theta = cur["value"], theta
    stop = f"{config.steps} steps"
    for k in range(1, config.steps + 1):
        warm = point
        trials, slope, state = _trials(opt, state, config, theta, g, k)
        accepted = False
        for i, cand in enumerate(trials):
            why = _branch_problem(scn, base, cand)
            if why is not None:
                if config.optimiser == "lbfgs" and i < len(trials) - 1:
                    continue  # a shorter step may stay on the branch
                stop = why + ", stopping"
                break
            h, g_new, p_new, st = evaluate(cand, warm, k)
            if st != Status.CONVERGED:
                if config.optimiser == "lbfgs" and i < len(trials) - 1:
                    continue
                stop = f"the solve of step {k} did not converge ({st.message}), stopping"
                break
            if config.optimiser == "lbfgs" and h["value"] > cur["value"] + ARMIJO * 0.5 ** i * slope:
                continue
            accepted = True
            break
        if not accepted:
            if stop == f"{config.steps} steps":
                stop = f"no decrease along the L-BFGS direction at step {k} (a local minimum), stopping"
            log(stop)
            break
        h["accepted"] = True
        theta, g, point, cur = cand, g_new, p_new, h
        if h["value"] < best_val:
            best_val, best_theta = h["value"], theta
        log(_bar(k, config.steps, f"t_e {h['t_e']:.5f} s  J {h['objective']:.6g}  penalty {h['penalty']:.1e}  "
                                  f"|grad| {h['grad_norm']:.1e}  {st.label}"))
    best = dataclasses.replace(scn, position=jnp.asarray(with_interior(base, best_theta).position),
                               euler_xyz=jnp.asarray(with_interior(base, best_theta).euler_xyz))
    return PathOptResult(best, history, stop)


def plot(before: Scenario, after: Scenario, history: list[dict[str, Any]], path: Path) -> Path:
    """The COM path r(s) before and after in 3D (control points dotted) and t_e* per step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxgrasp.model import bspline

    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    s = np.linspace(0, 1, 400)
    for scn, label in ((before, "before"), (after, "after")):
        r = np.asarray(bspline.evaluate(scn.position, jnp.asarray(s), scn.degree, nderiv=0)[:, 0, :])
        line, = ax.plot(r[:, 0], r[:, 1], r[:, 2], label=label)
        P = np.asarray(scn.position)
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=8, color=line.get_color())
    pts = np.concatenate([np.asarray(x.position) for x in (before, after)])
    mid, half = (pts.max(0) + pts.min(0)) / 2, (pts.max(0) - pts.min(0)).max() / 2
    for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):  # equal scales: true shape
        setlim(c - half, c + half)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="COM path r(s)")
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    acc = [h for h in history if h["accepted"]]
    ax2.plot([h["step"] for h in acc], [h["t_e"] for h in acc], "o-", label="accepted")
    rej = [h for h in history if not h["accepted"]]
    if rej:
        ax2.plot([h["step"] for h in rej], [h["t_e"] for h in rej], "x", color="0.5", label="line-search trial")
    ax2.set(xlabel="step", ylabel="t_e* [s]", title="optimal time per step")
    ax2.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def history_record(res: PathOptResult, opts: OCPOptions, config: PathOptConfig) -> dict[str, Any]:
    """The JSON of ``history.json``."""
    from jaxgrasp.runtime.provenance import provenance

    return {"provenance": provenance(), "scenario": res.scenario.name, "variant": opts.variant, "N": opts.N,
            "constraint_points": opts.constraint_points, "config": dataclasses.asdict(config),
            "t_e_start": res.t_e_start, "t_e_best": res.t_e_best, "stop": res.stop, "history": res.history}




__all__ = ["PathOptConfig", "PathOptResult", "history_record", "interior", "optimise", "plot",
           "reach_penalty", "gradient_program", "with_interior"]

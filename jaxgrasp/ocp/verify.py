"""Independent re-check of a plan on a fine time grid, away from the collocation nodes.

The continuous trajectory is rebuilt from the solution alone: s(t) and f_p(t) are the exact
cubics of the piecewise-constant jerks, the joint angles come from the closed-form IK at
s(t), and the joint speeds from q_dot = J(q)^-1 xi (not the q'(s) route the reduced
formulation uses). Every constraint group is re-evaluated at ``n_samples`` instants
(default 4001) and its largest violation reported, together with the paper's metrics
(Tables 1-2). Friction rows are evaluated with exact norms (no smoothing). Beside the sampled
worst values, ``Verification.certificate`` bounds the same point rows over every instant
(:mod:`jaxgrasp.ocp.certify`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import arms, friction, path
from jaxgrasp.ocp.certify import Certificate, certify_plan
from jaxgrasp.ocp.problem import propagate

VIOLATION_UNITS = {
    "normal_force": "N",
    "friction_cone": "N",
    "torsion": "N",
    "fp_bounds": "N",
    "joint_speed": "fraction of qdot_max",
    "jerk": "fraction of jerk_max",
    "boundary": "mixed (s, 1/s, 1/s^2, N/s)",
    "continuity": "mixed: largest jump of the (s, f_p) states between cubic pieces",
    "joint_path": "rad (full formulation: |q - q_IK(s)| at the nodes)",
}


@dataclasses.dataclass(frozen=True)
class Verification:
    """Fine-grid report of a plan: violations per constraint group (>= 0) and metrics."""

    violations: dict[str, float]
    metrics: dict[str, float]
    n_samples: int
    samples: dict[str, np.ndarray]
    certificate: Certificate | None = None
    """the certified bounds of the point rows over the whole motion (:mod:`jaxgrasp.ocp.certify`),
    None when not asked for."""

    def worst(self) -> tuple[str, float]:
        k = max(self.violations, key=lambda k: self.violations[k])
        return k, self.violations[k]

    @property
    def certified(self) -> bool:
        """A certificate was made and every family's bound is within its tolerance."""
        return self.certificate is not None and self.certificate.certified

    def within(self, *, friction_N: float = 0.05, joint_speed: float = 0.005, other: float = 1e-6) -> bool:
        v = self.violations
        return (
            max(v["normal_force"], v["friction_cone"], v["torsion"], v["fp_bounds"]) <= friction_N
            and v["joint_speed"] <= joint_speed
            and max(v["jerk"], v["boundary"], v["continuity"]) <= other
        )


def sample_trajectory(t_e, x, u, t):
    """Exact (s, f_p) states at times t from node states x (N+1, >=6) and jerks u (N, 2)."""
    N = u.shape[0]
    h = t_e / N
    k = jnp.clip(jnp.floor(t / h).astype(jnp.int32), 0, N - 1)
    tau = t - k * h
    return jax.vmap(propagate)(x[k, :6], u[k], tau)


def _fine_grid_one(scn, t_e, x, u, n_samples: int):
    t = jnp.linspace(0.0, t_e, n_samples)
    xs = sample_trajectory(t_e, x, u, t)
    s, fp, sd, fpd, sdd = xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3], xs[:, 4]
    s_c = jnp.clip(s, 0.0, 1.0)
    ns = friction.no_slip_constraints(scn, s_c, sd, sdd, fp, eps=0.0)
    # q on the fine grid is the IK's q(s), so J(q)^-1 xi = q'(s) s_dot exactly (tests/test_arms.py
    # checks the two routes agree); the IK derivative needs no batched LAPACK solve
    qd = arms.joint_speeds_path(scn, s_c, sd)
    ratio = jnp.abs(qd) / jnp.concatenate([scn.qdot_max, scn.qdot_max])
    mo = path.object_motion(scn, s_c, sd, sdd)
    rep = friction.contact_report(scn, s_c, sd, sdd, fp)
    return dict(t=t, s=s, f_p=fp, s_dot=sd, s_ddot=sdd, fp_dot=fpd, no_slip=ns, ratio=ratio,
                q_dot=qd, speed=jnp.linalg.norm(mo.r_dot, axis=-1),
                accel=jnp.linalg.norm(mo.r_ddot, axis=-1), omega=jnp.linalg.norm(mo.omega, axis=-1),
                omega_dot=jnp.linalg.norm(mo.omega_dot, axis=-1), **rep)


# a batch of plans of one shape: one program for every sweep point (verify_batch)
_fine_grid_batch = jax.jit(jax.vmap(_fine_grid_one, in_axes=(0, 0, 0, 0, None)), static_argnames=("n_samples",))
# plans per call of the batched check: a fixed width keeps one program for any sweep size
BATCH_WIDTH = 8


@functools.lru_cache(maxsize=None)
def _grid_program(n_samples: int):
    return jax.jit(functools.partial(_fine_grid_one, n_samples=n_samples))


def _stored_grid(args: tuple, n_samples: int):
    """The fine-grid program of one plan for these argument shapes, from the store of exported
    programs when the compile cache is on (a later process neither traces nor lowers it: the
    warm solve of benchmarks/end_to_end.py), else a plain jit."""
    from jaxgrasp.runtime import programs
    from jaxgrasp.model.scenario import Scenario

    return programs.stored("fine_grid", _grid_program(n_samples), (n_samples,), args, (Scenario,))


@functools.lru_cache(maxsize=None)
def _grid_batch_program(n_samples: int):
    return jax.jit(jax.vmap(functools.partial(_fine_grid_one, n_samples=n_samples)))


def _stored_grid_batch(args: tuple, n_samples: int):
    """The batched fine-grid program for these argument shapes, from the store of exported
    programs when the compile cache is on (a later process skips its trace, ~1 s per path
    shape: benchmarks/end_to_end.py), else a plain jit."""
    from jaxgrasp.runtime import programs
    from jaxgrasp.model.scenario import Scenario

    if programs.enable_persistent_cache() is None:
        return _grid_batch_program(n_samples)
    programs.register_pytree_types(Scenario)
    call, _ = programs.exported("fine_grid_batch", _grid_batch_program(n_samples), (n_samples,), args)
    return call


def fp_mean(t_e, x, u):
    """Time average (1/t_e) * integral of f_p, exact on the cubic pieces."""
    N = u.shape[0]
    h = t_e / N
    fp, fpd, fpdd = x[:-1, 1], x[:-1, 3], x[:-1, 5]
    integral = jnp.sum(h * fp + h**2 / 2 * fpd + h**3 / 6 * fpdd + h**4 / 24 * u[:, 1])
    return integral / t_e


def _require_finite(who: str, **arrays) -> None:
    """ValueError naming the first non-finite entry of a plan's arrays: the fine grid's maxima
    would otherwise drop a NaN (``max(0, nan)`` is 0) and report a broken plan as clean."""
    for name, a in arrays.items():
        a = np.asarray(a, dtype=float)
        bad = ~np.isfinite(a)
        if np.any(bad):
            first = np.unravel_index(int(np.argmax(bad)), a.shape)
            where = f" at index {tuple(int(i) for i in first)}" if a.ndim else ""
            raise ValueError(f"{who}: {name} has non-finite entries ({int(bad.sum())}, the first{where} "
                             f"{a[first]}): the fine-grid check needs a finite plan")


def verify(sol, n_samples: int = 4001, certify: bool = True) -> Verification:
    """Re-check a (single, unbatched) :class:`jaxgrasp.planning.planner.Solution` on a fine grid
    (and, with ``certify``, bound its point rows over the whole motion)."""
    return verify_plan(sol.params.scn, sol.options, sol.t_e, sol.x, sol.u, sol.objective, n_samples, certify)


def verify_plan(scn, opts, t_e, x, u, objective, n_samples: int = 4001, certify: bool = True) -> Verification:
    """Re-check any plan given by node states x (N+1, 6 or 18), jerks u (N, 2) and t_e, and
    (``certify``) attach its :class:`jaxgrasp.ocp.certify.Certificate`.

    Used for the JAX solver's plans and for the CasADi reference's alike.
    """
    if n_samples < 2000:
        raise ValueError(f"n_samples = {n_samples}: the fine grid needs at least 2000 instants")
    _require_finite("verify_plan", t_e=t_e, x=x, u=u)
    t_e, x, u = jnp.asarray(t_e), jnp.asarray(x), jnp.asarray(u)
    args = (scn.unlabelled(), t_e, x, u)
    g = jax.device_get(_stored_grid(args, n_samples)(*args))
    return _certified(_report(scn, opts, t_e, x, u, objective, g, n_samples), scn, opts, t_e, x, u, certify)


def _certified(ver: Verification, scn, opts, t_e, x, u, certify: bool) -> Verification:
    """``ver`` with the plan's certificate (its sampled values from ``ver``'s fine grid), if asked for."""
    if not certify:
        return ver
    cert = certify_plan(scn, t_e, np.asarray(x), np.asarray(u), feature_pieces=opts.feature_pieces,
                        samples=ver.samples)
    return dataclasses.replace(ver, certificate=cert)


def verify_batch(scns, opts, t_e, x, u, objective, n_samples: int = 4001, certify: bool = True) -> list[Verification]:
    """:func:`verify_plan` for many plans of one shape, the fine grid vmapped over them.

    ``scns``: a list of scenarios (one per plan; paths of different shapes go through as
    separate groups); ``t_e``, ``objective`` (B,), ``x`` (B, N+1, n_x), ``u`` (B, N, 2).
    The plans go through in chunks of ``BATCH_WIDTH`` (the last of each group padded with
    copies), one compiled program per path shape for any B; each is certified (``certify``)
    one at a time.
    """
    if n_samples < 2000:
        raise ValueError(f"n_samples = {n_samples}: the fine grid needs at least 2000 instants")
    t_e, x, u, objective = (np.asarray(a) for a in (t_e, x, u, objective))
    _require_finite("verify_batch", t_e=t_e, x=x, u=u)
    groups: dict = {}
    for j, scn in enumerate(scns):
        groups.setdefault(scn.unlabelled().shape_key(), []).append(j)
    chunks = []
    for members in groups.values():
        for i in range(0, len(members), BATCH_WIDTH):
            idx = members[i:i + BATCH_WIDTH]
            chunks.append((idx, idx + [idx[-1]] * (BATCH_WIDTH - len(idx))))

    def grid(chunk):
        _, pad = chunk
        stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[scns[j].unlabelled() for j in pad])
        args = (stacked, jnp.asarray(t_e[pad]), jnp.asarray(x[pad]), jnp.asarray(u[pad]))
        return jax.device_get(_stored_grid_batch(args, n_samples)(*args))

    # one chunk per core at a time (XLA runs programs dispatched from several threads at
    # once); a shape's first chunk alone, so that its program is compiled or loaded once
    firsts = {scns[c[0][0]].unlabelled().shape_key(): k for k, c in reversed(list(enumerate(chunks)))}
    grids: list = [None] * len(chunks)
    for k in firsts.values():
        grids[k] = grid(chunks[k])
    rest = [k for k in range(len(chunks)) if grids[k] is None]
    with ThreadPoolExecutor(_workers()) as ex:
        for k, g in zip(rest, ex.map(lambda k: grid(chunks[k]), rest)):
            grids[k] = g
    out: list = [None] * len(scns)
    for (idx, _), g in zip(chunks, grids):
        for k, j in enumerate(idx):
            gk = {key: v[k] for key, v in g.items()}
            out[j] = _report(scns[j], opts, t_e[j], x[j], u[j], objective[j], gk, n_samples)
    if certify:   # numpy for the most part: one plan per core at a time
        with ThreadPoolExecutor(_workers()) as ex:
            out = list(ex.map(lambda j: _certified(out[j], scns[j], opts, t_e[j], x[j], u[j], True), range(len(out))))
    return out


def warm_up(scns, opts, n_samples: int = 4001) -> None:
    """Compile (or load) :func:`verify_batch`'s program for the path shapes of ``scns`` ahead
    of the plans, e.g. on an idle core while the solver program compiles."""
    seen = set()
    for scn in scns:
        plain = scn.unlabelled()
        if plain.shape_key() in seen:
            continue
        seen.add(plain.shape_key())
        stacked = jax.tree_util.tree_map(lambda a: jnp.stack([a] * BATCH_WIDTH), plain)
        args = (stacked, jnp.ones((BATCH_WIDTH,)), jnp.zeros((BATCH_WIDTH, opts.N + 1, opts.n_x)),
                jnp.zeros((BATCH_WIDTH, opts.N, 2)))
        jax.block_until_ready(_stored_grid_batch(args, n_samples)(*args))


def warm_up_one(scn, opts, n_samples: int = 4001) -> None:
    """Load (or compile) :func:`verify_plan`'s program for ``scn``'s path shape and ``opts``, and
    the joint path's, on a dummy plan: run on a thread beside the solver program's load, the
    warm solve waits for the longer of the two (benchmarks/end_to_end.py)."""
    x = np.zeros((opts.N + 1, opts.n_x))
    x[:, 0] = np.linspace(0.0, 1.0, opts.N + 1)
    args = (scn.unlabelled(), jnp.asarray(1.0), jnp.asarray(x), jnp.asarray(np.zeros((opts.N, 2))))
    jax.block_until_ready(_stored_grid(args, n_samples)(*args))
    if opts.formulation != "full":
        arms.joint_angles_at(scn, x[:, 0])


def _workers() -> int:
    """CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@jax.jit
def _node_checks(t_e, x, u):
    """(largest mismatch between each node and the cubic piece that reaches it, the exact end
    state from the last piece (the node value is a decision variable), mean f_p): one program
    per N instead of op-by-op calls for every plan."""
    tau = t_e / u.shape[0]
    reach = jax.vmap(propagate, in_axes=(0, 0, None))(x[:-1, :6], u, tau)
    return jnp.max(jnp.abs(reach - x[1:, :6])), reach[-1], fp_mean(t_e, x, u)


def _report(scn, opts, t_e, x, u, objective, g, n_samples: int) -> Verification:
    """Violations and metrics of one plan from its fine-grid samples ``g``."""
    ns = g["no_slip"]
    pos = lambda a: float(max(0.0, np.max(a)))  # noqa: E731
    jerk = np.abs(np.asarray(u)) / np.asarray(scn.jerk_max) - 1.0
    xN = np.asarray(x[-1])
    x0 = np.asarray(x[0])
    bnd = [abs(x0[0]), abs(x0[2]), abs(x0[4]), abs(xN[0] - 1.0), abs(xN[2]), abs(xN[4])]
    if opts.variant == "vary":
        bnd += [abs(x0[3]), abs(x0[5]), abs(xN[3]), abs(xN[5])]
    from jaxgrasp.runtime import programs

    args = (jnp.asarray(t_e), jnp.asarray(x), jnp.asarray(u))
    continuity, end, f_p_mean = (np.asarray(a) for a in programs.stored("node_checks", _node_checks, None, args)(*args))
    bnd += [abs(end[0] - 1.0), abs(end[2]), abs(end[4])]
    viol = {
        "normal_force": pos(ns[:, 0:2]),
        "friction_cone": pos(ns[:, 2:4]),
        "torsion": pos(ns[:, 4:8]),
        "fp_bounds": pos(ns[:, 8:10]),
        "joint_speed": pos(g["ratio"] - 1.0),
        "jerk": pos(jerk),
        "boundary": float(max(bnd)),
        "continuity": float(continuity),
    }
    if opts.formulation == "full":
        q_ik = arms.joint_angles_at(scn, np.clip(np.asarray(x[:, 0]), 0.0, 1.0))
        d = np.asarray(x[:, 6:18]) - q_ik
        d = (d + np.pi) % (2 * np.pi) - np.pi
        viol["joint_path"] = float(np.max(np.abs(d)))
    else:
        viol["joint_path"] = 0.0
    fpn = np.asarray(x[:, 1])
    metrics = {
        "t_e": float(t_e),
        "objective": float(objective),
        "f_p0": float(fpn[0]),
        "f_p_max": float(np.max(g["f_p"])),
        "f_p_mean": float(f_p_mean),
        "max_speed": float(np.max(g["speed"])),
        "max_accel": float(np.max(g["accel"])),
        "max_omega": float(np.max(g["omega"])),
        "max_omega_dot": float(np.max(g["omega_dot"])),
        "max_joint_speed_ratio": float(np.max(g["ratio"])),
    }
    return Verification(violations=viol, metrics=metrics, n_samples=n_samples,
                        samples={k: np.asarray(v) for k, v in g.items()})

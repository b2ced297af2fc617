"""The two UR10e arms along the object path: flange targets, twists, joint path (eq. 30).

Frames (docs/model.md): the contact points are E_j = r + R R_BL r_BEj_l; the flange axes in F_0
are R R_BL R_L_TOOL_j; the flange origin is E_j - pad_offset z_tool; robot j sees these in
its base frame, T_base_j^-1 T_flange_world.

Joint path. q_j(s) is the closed-form IK branch ``scn.ik_branch[j]`` (branch order of
:mod:`jaxgrasp.model.kinematics`) made continuous along the path without ``unwrap``:

    q_j(s) = q_ik(0) + ik_wrap[j] + wrap(q_ik(s) - q_ik(0)),   wrap to (-pi, pi],

i.e. the representation of q_ik(s) (mod 2 pi, joint by joint) nearest to the start value
q_j(0) = q_ik(0) + ik_wrap[j]. This is exact as long as no joint moves more than pi away
from its start value along the path, which :func:`resolve_ik` checks on a fine grid (and
rejects otherwise). Its s-derivative is the exact derivative of the IK branch, so the
reduced formulation's joint speeds are q_j'(s) s_dot (:func:`joint_speeds_path`); the full
formulation's are J(q)^-1 xi (:func:`joint_velocities`, eq. 34).

Everything but the branch choice (:func:`resolve_ik`, the step after loading a scenario) is
pure JAX: jit-able, vmappable over ``s`` (any leading batch shape ``*b``) and over a batch of
scenarios (``jax.vmap`` over the pytree).
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model import frames, kinematics, path
from jaxgrasp.model.scenario import NUMERIC_FIELDS, Scenario, ScenarioError
from jaxgrasp.runtime import programs, records
from jaxgrasp.model.ik_diagnostics import (  # noqa: F401  (the path checks; their constants under arms too)
    JOINT_LIMIT, JUMP_TOL, SIGMA_MIN_THRESHOLD, _path_problem, _unreachable_reason, _wrap_np, branch_label)

log = logging.getLogger(__name__)


N_GRID = 1001
"""Number of s values on which :func:`resolve_ik` checks the path."""


SIDES = ("left", "right")


# ---------------------------------------------------------------------------------------
# Flange poses and twists
# ---------------------------------------------------------------------------------------

def _bases(scn) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    """(R, p) of the left and right bases in F_0."""
    out = []
    for xyz, rpy in ((scn.left_base_xyz, scn.left_base_rpy),
                     (scn.right_base_xyz, scn.right_base_rpy)):
        out.append((frames.rotation_rpy(rpy), jnp.asarray(xyz)))
    return out[0], out[1]


def _tool_rotations() -> tuple[Array, Array]:
    return frames.R_BL @ frames.R_L_TOOL_LEFT, frames.R_BL @ frames.R_L_TOOL_RIGHT


def _flange_world(scn, r: Array, R: Array) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    """Flange (rotation, origin) of each arm in F_0 for the object pose (r, R)."""
    r_l, r_r = frames.contact_offsets(scn)
    out = []
    for r_be, R_bt in zip((r_l, r_r), _tool_rotations()):
        E = r + jnp.einsum("...ij,jk,k->...i", R, frames.R_BL, r_be)
        R_f = frames.bmm(R, R_bt)
        p_f = E - scn.pad_offset * R_f[..., :, 2]
        out.append((R_f, p_f))
    return out[0], out[1]


def _to_base(R_b: Array, p_b: Array, R_f: Array, p_f: Array) -> Array:
    Rt = R_b.T
    return frames.homogeneous(frames.bmm(Rt, R_f), jnp.einsum("ij,...j->...i", Rt, p_f - p_b))


def flange_targets(
    scn, s: Float[ArrayLike, "*b"]
) -> tuple[Float[Array, "*b 4 4"], Float[Array, "*b 4 4"]]:
    """Flange poses (4x4, m) of the left and right arm, each in its own base frame."""
    s = jnp.asarray(s, dtype=jnp.float64)
    r, R = path.object_pose(scn, s)
    (Rl, pl), (Rr, pr) = _flange_world(scn, r, R)
    (Rbl, pbl), (Rbr, pbr) = _bases(scn)
    return _to_base(Rbl, pbl, Rl, pl), _to_base(Rbr, pbr, Rr, pr)


def flange_twists(
    scn, s: Float[ArrayLike, "*#b"], s_dot: Float[ArrayLike, "*#b"]
) -> tuple[Float[Array, "*#b 6"], Float[Array, "*#b 6"]]:
    """Flange twists xi_j = [v; omega] (m/s, rad/s) in base frame j (eq. 30b-c).

    v = r_dot + omega x (p_flange - r) is the velocity of the flange origin, omega the
    object's angular velocity (the grasp is rigid).
    """
    s = jnp.asarray(s, dtype=jnp.float64)
    s_dot = jnp.asarray(s_dot, dtype=jnp.float64)
    mo = path.object_motion(scn, s, s_dot, jnp.zeros_like(s_dot))
    (_, pl), (_, pr) = _flange_world(scn, mo.r, mo.R)
    out = []
    for (R_b, _), p_f in zip(_bases(scn), (pl, pr)):
        v = mo.r_dot + jnp.cross(mo.omega, p_f - mo.r)
        Rt = R_b.T
        out.append(jnp.concatenate([jnp.einsum("ij,...j->...i", Rt, v),
                                    jnp.einsum("ij,...j->...i", Rt, mo.omega)], -1))
    return out[0], out[1]


# ---------------------------------------------------------------------------------------
# Joint path
# ---------------------------------------------------------------------------------------

def joint_path(
    scn, s: Float[ArrayLike, "*b"]
) -> tuple[Float[Array, "*b 6"], Float[Array, "*b 6"]]:
    """Joint angles q_left(s), q_right(s) (rad) along the path, continuous in s.

    q_j(s) = q_ik(0) + ik_wrap[j] + wrap(q_ik(s) - q_ik(0)) on branch ``ik_branch[j]``
    (module docstring). One IK call serves both arms and the start pose.
    """
    s = jnp.asarray(s, dtype=jnp.float64)
    batch = s.shape
    s_all = jnp.concatenate([jnp.zeros((1,)), s.reshape(-1)])          # (N + 1,)
    q = _branch_ik(scn, s_all)                                         # (2, N + 1, 6)
    q0 = q[:, :1]
    q = (q0 + scn.ik_wrap[:, None, :] + kinematics.wrap_angle(q[:, 1:] - q0))
    return q[0].reshape(batch + (6,)), q[1].reshape(batch + (6,))


@jax.jit
def _joint_path_program(scn, s):
    return joint_path(scn, s)


def joint_angles_at(scn, s: Float[ArrayLike, "*b"]) -> np.ndarray:
    """(*b, 12) rad, [q_left, q_right] of :func:`joint_path` at concrete ``s``, on the host,
    from one jitted program per path shape (labels stripped): vmapped op by op it took 8.4 s
    of a cold ``python -m jaxgrasp.solve 3D1`` (benchmarks/results/compile_time.md)."""
    args = (scn.unlabelled(), jnp.asarray(s, dtype=jnp.float64))
    ql, qr = programs.stored("joint_path", _joint_path_program, None, args, (Scenario,))(*args)
    return np.concatenate([np.asarray(ql), np.asarray(qr)], -1)


def joint_path_derivative(
    scn, s: Float[ArrayLike, "*b"]
) -> tuple[Float[Array, "*b 6"], Float[Array, "*b 6"]]:
    """dq_left/ds, dq_right/ds (rad per unit s): forward-mode derivative of the IK path.

    ``joint_path`` acts elementwise on ``s``, so one JVP with tangent 1 gives the
    derivative at every s of the batch.
    """
    s = jnp.asarray(s, dtype=jnp.float64)
    # the start pose and the wrapping of joint_path only add constants (wrap_angle has
    # derivative 1), so the derivative is that of the seeded IK branch at s alone
    _, dq = jax.jvp(lambda x: _branch_ik(scn, x), (s,), (jnp.ones_like(s),))
    return dq[0], dq[1]


def _branch_ik(scn, s: Array) -> Array:
    """(2, *b, 6): the IK solution of the seeded branch of each arm at s (in (-pi, pi])."""
    _require_ik(scn)
    batch = s.shape
    T = jnp.stack(flange_targets(scn, s.reshape(-1)))                  # (2, B, 4, 4)
    q = kinematics.inverse_kinematics_branch(T, scn.ik_branch.reshape(2, 1))  # (2, B, 6)
    return q.reshape((2,) + batch + (6,))


def joint_speeds_path(
    scn, s: Float[ArrayLike, "*#b"], s_dot: Float[ArrayLike, "*#b"]
) -> Float[Array, "*#b 12"]:
    """Reduced formulation: q_dot = [q_left'(s); q_right'(s)] s_dot (rad/s), left first."""
    dql, dqr = joint_path_derivative(scn, s)
    sd = jnp.asarray(s_dot, dtype=jnp.float64)[..., None]
    return jnp.concatenate([dql * sd, dqr * sd], -1)


def joint_velocities(
    scn,
    q_left: Float[ArrayLike, "*#b 6"],
    q_right: Float[ArrayLike, "*#b 6"],
    s: Float[ArrayLike, "*#b"],
    s_dot: Float[ArrayLike, "*#b"],
) -> Float[Array, "*#b 12"]:
    """Full formulation: q_dot_j = J_j(q_j)^-1 xi_j(s, s_dot) (eq. 34), left then right."""
    return joint_velocities_from_twists(q_left, q_right, *flange_twists(scn, s, s_dot))


def joint_velocities_from_twists(
    q_left: Float[ArrayLike, "*#b 6"],
    q_right: Float[ArrayLike, "*#b 6"],
    xi_left: Float[ArrayLike, "*#b 6"],
    xi_right: Float[ArrayLike, "*#b 6"],
) -> Float[Array, "*#b 12"]:
    """q_dot_j = J_j(q_j)^-1 xi_j for given flange twists (base frame j), left then right.

    Both arms in one batched Jacobian and 6x6 solve (the two arms' kinematics are the same
    function): half the traced program of two calls (``benchmarks/full_form_profile.py``)."""
    q = jnp.stack(jnp.broadcast_arrays(jnp.asarray(q_left), jnp.asarray(q_right)), -2)      # (*b, 2, 6)
    xi = jnp.stack(jnp.broadcast_arrays(jnp.asarray(xi_left), jnp.asarray(xi_right)), -2)
    J = kinematics.jacobian(q)
    batch = jnp.broadcast_shapes(J.shape[:-2], xi.shape[:-1])
    J = jnp.broadcast_to(J, batch + (6, 6))
    xi = jnp.broadcast_to(xi, batch + (6,))
    qd = frames.solve_small(J, xi)  # no batched LAPACK call (see solve_small)
    return qd.reshape(qd.shape[:-2] + (12,))


# ---------------------------------------------------------------------------------------
# Branch choice and path check (host code, before tracing)
# ---------------------------------------------------------------------------------------


def _canonical(scn: Scenario) -> Scenario:
    """Same numbers, neutral static labels, so jitted helpers compile once per shape."""
    return dataclasses.replace(scn, name="_", source="_", has_seeds=False, ik_resolved=False)


@jax.jit
def _grid_targets(scn, s):
    """Flange targets of both arms on a grid, stacked: (2, n, 4, 4)."""
    return jnp.stack(flange_targets(scn, s))


def _grid_ik(scn, s: np.ndarray):
    """All branches of both arms on a grid, in NumPy: q (2, n, 8, 6), valid, indicators,
    sigma_min (only the flange targets are jitted: one small program per path shape, stored)."""
    args = (scn, jnp.asarray(s))
    T = np.asarray(jax.device_get(programs.stored("grid_targets", _grid_targets, None, args, (Scenario,))(*args)))
    q, valid, ind = kinematics.inverse_kinematics_diagnostics(T, xp=np)
    sig = kinematics.sigma_min(kinematics.jacobian(q, xp=np), xp=np)
    return q, valid, ind, sig


@jax.jit
def _grid_twists(scn, s):
    """Flange twists per unit s_dot of both arms on a grid, stacked: (2, n, 6)."""
    return jnp.stack(flange_twists(scn, s, jnp.ones_like(s)))


@dataclasses.dataclass(frozen=True)
class IKBranches:
    """The IK branch choice of both arms for one scenario (:func:`choose_ik_branches`)."""

    branch: tuple[int, int]
    """closed-form IK branch (:mod:`jaxgrasp.model.kinematics` order) followed by [left, right]."""
    wrap: np.ndarray
    """(2, 6) rad, multiples of 2 pi added to the IK angles so q(0) lies nearest the seed."""
    notes: tuple[str, ...]
    """how each arm's branch was chosen (what :func:`resolve_ik` logs)."""

    def apply(self, scn: Scenario) -> Scenario:
        """``scn`` with these branches (``ik_resolved`` set)."""
        return scn.replace(ik_branch=jnp.asarray(self.branch, dtype=jnp.int32),
                           ik_wrap=np.array(self.wrap), ik_resolved=True)


_IK_MEMO: collections.OrderedDict = collections.OrderedDict()
_IK_MEMO_SIZE = 64
"""Branch choices kept per scenario content, so that a planner call on a freshly loaded
scenario does not repeat the path check each time (0.37 s a call on 3D1, as much as a solve:
benchmarks/results/same_iterates.md)."""
_IK_MEMO_LOCK = threading.Lock()


def _ik_memo_key(scn: Scenario, n_grid: int) -> tuple | None:
    """The numbers the branch choice can depend on (every numeric field but the choice itself),
    or None for traced fields (no memo)."""
    parts = []
    for name in NUMERIC_FIELDS:
        v = getattr(scn, name)
        if isinstance(v, jax.core.Tracer):
            return None
        a = np.asarray(v)
        parts.append((name, a.dtype.str, a.shape, a.tobytes()))
    return (n_grid, scn.degree, scn.has_seeds, tuple(parts))


def _key_text(key: tuple) -> str:
    return repr(key[:3]) + "".join(f"{n}:{d}:{sh}:{b.hex()}" for n, d, sh, b in key[3])


def _recalled(key: tuple) -> IKBranches | None:
    """The branch choice an earlier process made for these numbers with this source
    (:func:`jaxgrasp.runtime.records.recall`: the path check costs ~0.4 s of a warm
    ``solve``, benchmarks/end_to_end.py), checked as input; None when there is none."""
    rec = records.recall("ik_branches", _key_text(key))
    try:
        branch = tuple(int(b) for b in rec["branch"])
        wrap = np.asarray(rec["wrap"], dtype=np.float64)
        notes = tuple(str(n) for n in rec["notes"])
    except (TypeError, KeyError, ValueError):
        return None
    if (len(branch) != 2 or not all(0 <= b < kinematics.N_BRANCHES for b in branch)
            or wrap.shape != (2, 6) or not np.all(np.isfinite(wrap)) or len(notes) != 2):
        return None
    return IKBranches(branch=branch, wrap=wrap, notes=notes)


def resolve_ik(scn: Scenario, *, n_grid: int = N_GRID) -> Scenario:
    """``scn`` with its IK branches chosen and its path checked (:func:`choose_ik_branches`);
    the step between :func:`jaxgrasp.model.scenario.load_scenario` and anything that needs the
    joint path. Raises :class:`ScenarioError` naming the s of the first path problem.
    A scenario of the same numbers as one resolved before (in this process, or in an earlier
    one with the compile cache on) reuses that choice."""
    key = _ik_memo_key(scn, n_grid)
    with _IK_MEMO_LOCK:
        res = _IK_MEMO.get(key) if key is not None else None
        if res is not None:
            _IK_MEMO.move_to_end(key)
    if res is None and key is not None:
        res = _recalled(key)
    if res is None:
        res = choose_ik_branches(scn, n_grid=n_grid)
        log.info("%s: IK %s", scn.name, "; ".join(res.notes))
        if key is not None:
            records.remember("ik_branches", _key_text(key), {
                "branch": list(res.branch), "wrap": res.wrap.tolist(), "notes": list(res.notes)})
        if key is not None:
            with _IK_MEMO_LOCK:
                _IK_MEMO[key] = res
                while len(_IK_MEMO) > _IK_MEMO_SIZE:
                    _IK_MEMO.popitem(last=False)
    return res.apply(scn)


def ensure_ik(scn: Scenario) -> Scenario:
    """``scn`` if its IK branches are chosen, else :func:`resolve_ik` of it (the planner's
    entry points call this, so a freshly loaded scenario plans as before)."""
    return scn if scn.ik_resolved else resolve_ik(scn)


def _require_ik(scn) -> None:
    """ValueError before tracing when the joint path is asked of a scenario without branches."""
    if not scn.ik_resolved:
        raise ValueError(f"{scn.source}: the IK branches are not chosen: call "
                         "jaxgrasp.model.arms.resolve_ik(scn) after load_scenario")


def choose_ik_branches(scn: Scenario, *, n_grid: int = N_GRID) -> IKBranches:
    """Choose the IK branch and 2 pi offsets of each arm and check the whole path.

    With seeds (``scn.has_seeds``) each arm takes, at s = 0, the valid branch nearest its
    seed (distance of the angles mod 2 pi), and ``ik_wrap`` puts q(0) nearest the seed.
    Without seeds, among the elbow-up branches (:func:`kinematics.elbow_up`, world z up)
    valid at s = 0, the one whose smallest sigma_min(J) over the path is largest; if none
    survives the path check, any branch; the choice is logged (``logging`` INFO,
    logger ``jaxgrasp.model.arms``) and readable with :func:`branch_label`.

    The path is then checked on ``n_grid`` values of s: reachability, singularity
    (sigma_min(J) >= ``SIGMA_MIN_THRESHOLD``), branch switches (jumps > ``JUMP_TOL``),
    joints moving more than pi from their start, joint limits. The first problem raises
    :class:`ScenarioError` with key ``path.position`` and value ``s = ...`` (or
    ``ik.q0_<side>`` when the seed itself puts a joint beyond its limit).

    Returns the :class:`IKBranches` (host code, NumPy; the flange targets are jitted).
    """
    s = np.linspace(0.0, 1.0, n_grid)
    canon = _canonical(scn)
    grid = _grid_ik(canon, s)
    seeds = (np.asarray(scn.q0_left), np.asarray(scn.q0_right))
    branches, wraps, notes = [], [], []
    for j, side in enumerate(SIDES):
        q_all, valid_all, sig_all = grid[0][j], grid[1][j], grid[3][j]
        ind_all = {k: v[j] for k, v in grid[2].items()}
        if not valid_all[0].any():
            reason = _unreachable_reason({k: float(v[0].max()) for k, v in ind_all.items()})
            raise ScenarioError(scn.source, "path.position", f"s = {s[0]:.4f}",
                                f"{side} arm: start pose: {reason}")
        if scn.has_seeds:
            dist = np.linalg.norm(_wrap_np(q_all[0] - seeds[j]), axis=-1)
            dist[~valid_all[0]] = np.inf
            b = int(np.argmin(dist))
            wrap = 2 * np.pi * np.round((seeds[j] - q_all[0, b]) / (2 * np.pi)) + 0.0
            notes.append(f"{side}: {branch_label(b)}, seed distance {dist[b]:.2e} rad")
            q0 = q_all[0, b] + wrap
            over = np.abs(q0) > np.asarray(JOINT_LIMIT) + 1e-12
            if over.any():
                k = int(np.argmax(over))
                raise ScenarioError(scn.source, f"ik.q0_{side}", seeds[j].tolist(),
                                    f"joint {k + 1} starts at {q0[k]:.4f} rad, beyond its "
                                    f"limit +-{JOINT_LIMIT[k]:.4f} rad")
        else:
            R_b = np.asarray(_bases(scn)[j][0])
            up = kinematics.elbow_up(q_all[0], R_b, xp=np)
            order = sorted(range(kinematics.N_BRANCHES),
                           key=lambda k: (not (valid_all[0, k] and up[k]),
                                          -_branch_score(valid_all[:, k], sig_all[:, k])))
            b = order[0]
            wrap = np.zeros(6)
            notes.append(f"{side}: {branch_label(b)} ({'elbow up' if up[b] else 'elbow down'}, "
                         f"min sigma_min {_branch_score(valid_all[:, b], sig_all[:, b]):.3g})")
        branches.append(b)
        wraps.append(wrap)
    for j, side in enumerate(SIDES):
        b = branches[j]
        problem = _path_problem(
            side, b, s, grid[0][j][:, b], grid[1][j][:, b],
            {k: v[j][:, b] for k, v in grid[2].items()}, grid[3][j][:, b],
            wraps[j],
        )
        if problem is not None:
            i, reason = problem
            raise ScenarioError(scn.source, "path.position", f"s = {s[i]:.4f}", reason)
    return IKBranches(branch=(int(branches[0]), int(branches[1])), wrap=np.stack(wraps),
                      notes=tuple(notes))


def _branch_score(valid: np.ndarray, sig: np.ndarray) -> float:
    """Smallest sigma_min over the path, -inf if the branch is invalid somewhere."""
    return float(sig.min()) if valid.all() else -np.inf


def path_report(scn: Scenario, *, n_grid: int = N_GRID) -> dict[str, np.ndarray]:
    """Diagnostics of a resolved scenario on a grid of s (host code, NumPy results).

    Keys: ``s`` (n,); ``q_left``, ``q_right`` (n, 6) rad, the closed form of
    :func:`joint_path`; ``dq_left``, ``dq_right`` (n, 6) rad per unit s, q'(s) = J^-1 xi
    with xi the flange twist for s_dot = 1 (eq. 34); ``sigma_min_left``,
    ``sigma_min_right`` (n,) m/rad.
    """
    _require_ik(scn)
    s = np.linspace(0.0, 1.0, n_grid)
    canon = _canonical(scn)
    T = np.asarray(jax.device_get(_grid_targets(canon, jnp.asarray(s))))
    xi = np.asarray(jax.device_get(_grid_twists(canon, jnp.asarray(s))))
    q_all, _ = kinematics.inverse_kinematics(T, xp=np)
    out: dict[str, np.ndarray] = {"s": s}
    for j, side in enumerate(SIDES):
        b = int(scn.ik_branch[j])
        q = q_all[j][:, b]
        q = q[0] + np.asarray(scn.ik_wrap[j]) + _wrap_np(q - q[0])
        J = kinematics.jacobian(q, xp=np)
        out[f"q_{side}"] = q
        out[f"dq_{side}"] = np.linalg.solve(J, xi[j][..., None])[..., 0]
        out[f"sigma_min_{side}"] = kinematics.sigma_min(J, xp=np)
    return out


__all__ = [
    "SIGMA_MIN_THRESHOLD",
    "N_GRID",
    "JUMP_TOL",
    "JOINT_LIMIT",
    "flange_targets",
    "flange_twists",
    "joint_path",
    "joint_path_derivative",
    "joint_speeds_path",
    "joint_velocities",
    "branch_label",
    "IKBranches",
    "choose_ik_branches",
    "resolve_ik",
    "ensure_ik",
    "path_report",
]

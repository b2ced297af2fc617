"""Simulation check of a planned motion: two simulated UR10e arms carry the box (issue 6).

A plan (the JSON of ``python -m jaxgrasp.solve --json``, a dict with the same keys, or an
object with ``t_e``, ``x``, ``u`` such as a :class:`jaxgrasp.planner.Solution` or the CasADi
reference's solution) is executed in the cell of :mod:`jaxgrasp.sim_scene` under the
admittance control of :mod:`jaxgrasp.admittance`:

1. squeeze-up (``t_squeeze`` = 3 s before the motion, as in the paper): the box starts at
   the path start, held up by a supporting force m_true g at its COM (a hand); the desired
   internal force ramps smoothly from 0 to f_p(0) over the first half, then the support is
   released smoothly over the next quarter and the arms hold the box alone;
2. the motion, 0 <= t <= t_e: the desired pad poses, twists and f_p(t) follow the plan
   (the exact cubic pieces between its nodes, :func:`jaxgrasp.verify.sample_trajectory`);
3. ``t_after`` of hold at the end pose.

Time t = 0 is the start of the motion; records start at -t_squeeze.

Two back ends run the same controller code (:func:`jaxgrasp.admittance.control_step`):
:func:`rollout` (C MuJoCo, a Python loop over a jitted controller step; single rollouts,
tests) and :func:`rollout_mjx` (MJX, the whole rollout under ``jit`` in one ``lax.scan``;
:func:`rollout_mjx_batch` vmaps it over the true mu, mass, COM offset and plans).

Metrics (:func:`metrics`, eqs. 36-38 for the force indices), from the time the support is
fully released (slip) or over the motion 0 <= t <= t_e (forces):

- ``slip_max_mm``: largest tangential displacement, in the pad plane, of the box point that
  sat at a pad centre when the support was released, relative to that pad's skin (the body
  carrying the contact spheres: rigid in the pad plane, so the metric holds no pad
  deflection, and the spheres are welded to it, so no rolling either; the skin's normal
  slide and tilt do not move the pad centre tangentially). It is relative sliding at the
  contacts, in two parts: friction-limited sliding (mu_true below the need) and a floor
  that does not depend on mu, the drift of MuJoCo's velocity-level soft friction under the
  accelerations of the motion (:mod:`jaxgrasp.sim_scene`: 0.36 mm on 3D1 const at mu = 0.53
  and at mu = 3 alike; a static hold creeps ~0.02 mm/s); ``rot_slip_max_deg``: largest
  rotation of the box relative to a pad about the pad normal;
- ``track_err_max_mm``: largest distance of the box centre from its planned position;
- ``eps_{l,r}_{max,med}``: normal-force accuracy indices (eqs. 36-38), sensed vs model;
- ``slip_started_s``: first time the slip passes ``slip_threshold_mm`` or the rotation
  ``rot_threshold_deg`` (None if never);
- ``dropped`` / ``dropped_s``: whether and when the box centre first came
  ``drop_threshold_mm`` from the plan after the release (then the slip figures only
  measure the fall);
- force tracking: largest |f_N,sensed - f_N,model|, largest friction use
  |f_T| / (mu_true |f_N|) per pad.

Command line::

    python -m jaxgrasp.rollout SCENARIO.toml --plan PLAN.json [--mu-true X]
        [--backend c|mjx] [--json OUT.json] [--plot OUT.png] [--video OUT.mp4] [--force]

The plan must record status ``converged`` and the scenario's name (as ``python -m
jaxgrasp.solve --json`` writes them); ``--force`` runs any other plan with a warning.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from jaxgrasp import admittance, arms, frames, grasp, path, sim_scene
from jaxgrasp.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots
from jaxgrasp.scenario import GRAVITY
from jaxgrasp.verify import sample_trajectory

# ---------------------------------------------------------------------------------------
# Plans
# ---------------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan: free final time, node states of the (s, f_p) triple integrator, jerks."""

    t_e: Float[Array, ""]
    """s, motion time."""
    x: Float[Array, "N1 6"]
    """node states [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot] (N + 1 nodes)."""
    u: Float[Array, "N 2"]
    """piecewise-constant jerks [s''', f_p'''] on the N intervals."""


def as_plan(obj: Any) -> Plan:
    """A :class:`Plan` from a plan JSON path, a dict with the JSON keys, or an object with
    ``t_e``, ``x`` (N + 1, >= 6) and ``u`` (N, 2) attributes (``Solution``, CasADi result)."""
    if isinstance(obj, Plan):
        return obj
    if isinstance(obj, (str, Path)):
        rec = read_plan_json(obj)
        try:
            return as_plan(rec)
        except ValueError as exc:
            raise ValueError(f"{obj}: {exc}") from None
    if isinstance(obj, dict):
        if "x" in obj and "t_e" in obj:
            x = _numbers(obj, "x", 2)
            if x.shape[1] < 6:
                raise ValueError(f"plan: x must have >= 6 columns, got {x.shape}")
            x = x[:, :6]
        else:
            keys = ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")
            missing = [k for k in ("t", *keys, "u") if k not in obj]
            if missing:
                raise ValueError(f"plan: missing keys {missing}")
            cols = [_numbers(obj, k, 1) for k in keys]
            if len({c.shape for c in cols}) > 1:
                raise ValueError(f"plan: the node series {', '.join(keys)} differ in length "
                                 f"({', '.join(str(c.size) for c in cols)})")
            x = np.stack(cols, -1)
        if "t_e" in obj:
            t_e = float(_numbers(obj, "t_e", 0))
        else:
            t = _numbers(obj, "t", 1)
            if t.size == 0:
                raise ValueError("plan: t is empty")
            t_e = float(t[-1])
        u = _numbers(obj, "u", 2)
    else:
        t_e, x, u = float(np.asarray(obj.t_e)), np.asarray(obj.x, dtype=float)[:, :6], np.asarray(obj.u, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2 or u.shape[0] < 1 or x.shape != (u.shape[0] + 1, 6):
        raise ValueError(f"plan: x must be (N + 1, 6) and u (N, 2) with N >= 1, got {x.shape} and {u.shape}")
    if not (np.isfinite(t_e) and t_e > 0 and np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ValueError(f"plan: non-finite values or t_e <= 0 (t_e = {t_e})")
    return Plan(t_e=jnp.asarray(t_e), x=jnp.asarray(x), u=jnp.asarray(u))


def _numbers(obj: dict, key: str, ndim: int) -> np.ndarray:
    """obj[key] as a float array of ``ndim`` dimensions (numbers only, no strings or bools)."""
    def ok(v, d):
        if d == 0:
            return isinstance(v, (int, float)) and not isinstance(v, bool)
        return isinstance(v, list) and all(ok(e, d - 1) for e in v)

    v = obj[key]
    if not ok(v, ndim) or (ndim == 2 and len({len(r) for r in v}) > 1):
        raise ValueError(f"plan: {key} must be {'a number' if ndim == 0 else f'a {ndim}-D list of numbers'}")
    return np.asarray(v, dtype=float).reshape(-1, 2) if ndim == 2 and not v else np.asarray(v, dtype=float)


def read_plan_json(path: str | Path) -> dict[str, Any]:
    """The plan JSON object at ``path``; a ValueError naming the file when it cannot be read,
    is not valid JSON (e.g. truncated) or is not a JSON object."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ValueError(f"{path}: cannot read the plan: {why}") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno}); "
                         "is the file truncated?") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected a JSON object (a plan of python -m jaxgrasp.solve --json), "
                         f"got {type(obj).__name__}")
    return obj


def plan_mismatches(rec: dict[str, Any], scn) -> list[str]:
    """Why the plan record ``rec`` should not be run on ``scn``: a status other than
    ``converged``, or a scenario name other than ``scn.name`` (both as recorded by
    ``python -m jaxgrasp.solve --json``); empty when it fits."""
    out = []
    status = rec.get("status")
    if status != "converged":
        out.append("the plan records no status" if status is None
                   else f"the plan's status is {status!r}, not 'converged'")
    name = rec.get("scenario")
    if name != scn.name:
        out.append("the plan records no scenario" if name is None
                   else f"the plan was made for scenario {name!r}, not {scn.name!r}")
    return out


def static_plan(f_p: float, duration: float, N: int = 10) -> Plan:
    """A plan that holds the box at the path start with constant f_p for ``duration`` s."""
    x = np.zeros((N + 1, 6))
    x[:, 1] = f_p
    return Plan(t_e=jnp.asarray(float(duration)), x=jnp.asarray(x), u=jnp.zeros((N, 2)))


# ---------------------------------------------------------------------------------------
# Configuration and reference
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """Host-side settings of a rollout (static)."""

    scene: sim_scene.SceneConfig = sim_scene.SceneConfig()
    """the simulated cell."""
    t_squeeze: float = 3.0
    """s, squeeze-up before the motion (paper: roughly 3 s)."""
    t_after: float = 0.5
    """s, hold at the end pose after the motion."""
    slip_threshold_mm: float = 1.0
    """tangential slip counted as the start of slipping (the cell's mu-independent floor
    over a ~5 s campaign motion is 0.1-0.4 mm, see ``slip_max_mm``)."""
    rot_threshold_deg: float = 1.0
    """rotation about the pad normal counted as the start of slipping."""
    drop_threshold_mm: float = 50.0
    """The box counts as dropped (lost from the grasp) once its centre is this far from the
    planned position after the support is released; nominal tracking is ~0.5 mm, and a
    dropped box's "slip" (tens of metres of fall) means nothing."""
    feedforward: bool = True
    """joint torque feed-forward M(q) q_ddot_d + bias - passive (the planned joint
    accelerations, the arms' own gravity and Coriolis terms, joint damping), as an
    industrial arm controller applies; without it the servos lag the plan by ~1 mm."""

    control_dt: float = 0.002
    """s, controller period (500 Hz, as in the paper); a multiple of the simulation step.
    Between controller updates the robots' own servos advance their joint reference with
    the last commanded joint velocity at every simulation step (like ``speedj``)."""

    @property
    def dt(self) -> float:
        """s, the controller period: the time step of the reference and of the records."""
        return self.control_dt

    @property
    def substeps(self) -> int:
        """simulation steps per controller period."""
        k = int(round(self.control_dt / self.scene.timestep))
        if k < 1 or abs(k * self.scene.timestep - self.control_dt) > 1e-12:
            raise ValueError(f"control_dt {self.control_dt} is not a multiple of the "
                             f"simulation step {self.scene.timestep}")
        return k

    @property
    def t_release(self) -> float:
        """s (negative), end of the support release; slip is measured from here."""
        return -0.25 * self.t_squeeze

    def n_steps(self, t_e: float) -> int:
        return int(math.ceil((self.t_squeeze + float(t_e) + self.t_after) / self.dt - 1e-9))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Reference:
    """Planned quantities at every control instant t_k = -t_squeeze + k dt (leading axis n)."""

    t: Float[Array, "n"]
    """s, time (0 = motion start)."""
    s: Float[Array, "n"]
    s_dot: Float[Array, "n"]
    f_p: Float[Array, "n"]
    """N, desired internal force (squeeze ramp before the motion)."""
    ctrl: ControlReference
    """desired pad poses, twists, f_pd, z_l, r_BE (n leading)."""
    box_c: Float[Array, "n 3"]
    """m, planned position of the box centre C."""
    box_R: Float[Array, "n 3 3"]
    """planned box orientation R."""
    R_0l: Float[Array, "n 3 3"]
    """planned contact frame F_l in F_0."""
    f_model: Float[Array, "n 2 3"]
    """N, model pad forces in F_l, [f_Tx, f_Ty, f_N] (eq. 10-11), [left, right]."""
    t_model: Float[Array, "n 2 3"]
    """N m, model pad torques in F_l."""
    support: Float[Array, "n"]
    """N, upward supporting force on the box COM (squeeze-up only), per unit m_true g."""
    in_motion: Float[Array, "n"]
    """1.0 for 0 <= t <= t_e."""
    qdd_d: Float[Array, "n 2 6"]
    """rad/s^2, planned joint accelerations q''(s) s_dot^2 + q'(s) s_ddot (feed-forward)."""


def _smoothstep(x):
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def reference(scn, plan: Plan, n_steps: int, cfg: RolloutConfig = RolloutConfig()) -> Reference:
    """The :class:`Reference` of ``plan`` on ``n_steps`` control instants (pure JAX)."""
    dt, T = cfg.dt, cfg.t_squeeze
    t = -T + dt * jnp.arange(n_steps)
    tc = jnp.clip(t, 0.0, plan.t_e)
    xs = sample_trajectory(plan.t_e, plan.x, plan.u, tc)
    moving = (t >= 0.0) & (t <= plan.t_e)
    s = jnp.where(t < 0.0, 0.0, xs[:, 0])
    sd = jnp.where(moving, xs[:, 2], 0.0)
    sdd = jnp.where(moving, xs[:, 4], 0.0)
    f_p = jnp.where(t < 0.0, plan.x[0, 1] * _smoothstep((t + T) / (0.5 * T)), xs[:, 1])
    support = 1.0 - _smoothstep((t + 0.5 * T) / (0.25 * T))
    mo = path.object_motion(scn, jnp.clip(s, 0.0, 1.0), sd, sdd)
    R0l, r_l, r_r = grasp.contact_frame(scn, mo.R)
    cw = grasp.contact_wrenches(scn, mo, f_p)
    E = jnp.stack([mo.r + r_l, mo.r + r_r], 1)                                  # (n, 2, 3)
    R_d = jnp.stack([R0l @ frames.R_L_TOOL_LEFT, R0l @ frames.R_L_TOOL_RIGHT], 1)
    w = jnp.broadcast_to(mo.omega[:, None, :], E.shape)
    v = mo.r_dot[:, None, :] + jnp.cross(w, E - mo.r[:, None, :])
    ctrl = ControlReference(p_d=E, R_d=R_d, v_d=v, w_d=w, f_pd=f_p, z_l=R0l[..., :, 2],
                            r_BE=jnp.stack([r_l, r_r], 1))
    box_c = mo.r - jnp.einsum("nij,j->ni", mo.R, jnp.asarray(_com_in_box(scn)))
    s_c = jnp.clip(s, 0.0, 1.0)

    def qpath(x):
        return jnp.stack(arms.joint_path(scn, x), -2)

    def dq(x):
        return jax.jvp(qpath, (x,), (jnp.ones_like(x),))

    _, q1 = dq(s_c)
    _, q2 = jax.jvp(lambda x: dq(x)[1], (s_c,), (jnp.ones_like(s_c),))
    qdd = q2 * (sd**2)[:, None, None] + q1 * sdd[:, None, None]
    return Reference(t=t, s=s, s_dot=sd, f_p=f_p, ctrl=ctrl, box_c=box_c, box_R=mo.R, R_0l=R0l,
                     f_model=jnp.stack([cw.f_l_local, cw.f_r_local], 1),
                     t_model=jnp.stack([cw.t_l_local, cw.t_r_local], 1),
                     support=support, in_motion=moving.astype(jnp.float64), qdd_d=qdd)


def _com_in_box(scn) -> Array:
    ex, ey = scn.com_offset[0], scn.com_offset[1]
    return jnp.stack([0.0 * ex, ey, -ex])


def start_joints(scn) -> tuple[np.ndarray, np.ndarray]:
    """q_left(0), q_right(0) from the scenario's IK branches (rad)."""
    ql, qr = arms.joint_path(scn, jnp.asarray(0.0))
    return np.asarray(ql), np.asarray(qr)


# ---------------------------------------------------------------------------------------
# Records and metrics
# ---------------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Records:
    """What a rollout records at every control instant (leading axis n)."""

    q: Float[Array, "n 2 6"]
    """rad, measured joints."""
    box_pos: Float[Array, "n 3"]
    """m, box centre C (body frame origin) in F_0."""
    box_quat: Float[Array, "n 4"]
    """box orientation (w, x, y, z)."""
    pad_pos: Float[Array, "n 2 3"]
    """m, pad centres (tcp sites) in F_0."""
    pad_mat: Float[Array, "n 2 3 3"]
    """pad (tool) axes in F_0."""
    wrench: Float[Array, "n 2 6"]
    """sensed pad-on-box wrenches [f; t] in F_0 (N, N m about the pad centre)."""
    qd_c: Float[Array, "n 2 6"]
    """rad/s, commanded joint velocities."""
    dh_p: Float[Array, "n 6"]
    """internal-wrench error Delta h_p (N, N m) seen by the controller."""


def pad_poses_fk(scn, q: Float[Array, "*b 2 6"]) -> tuple[Array, Array]:
    """(R, p) of the nominal pad frames (tool axes, origin pad_offset in front of the flange)
    from the joints by forward kinematics (rigid pads)."""
    robots = Robots.from_scenario(scn)
    R, p = admittance.flange_pose(robots, q)
    return R, p + robots.pad_offset * R[..., :, 2]


def _angle_about_z(R):
    return jnp.arctan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1])


def slip_series(scn, rec: Records, k0) -> tuple[Array, Array]:
    """Tangential slip (m) and rotation about the normal (rad) of the box relative to each
    pad since instant k0, shapes (n, 2)."""
    R_p, p_p = rec.pad_mat, rec.pad_pos                                      # (n,2,3,3),(n,2,3)
    c = rec.box_pos
    R_b = admittance.quat_to_matrix(rec.box_quat)
    # box point at the pad centre at k0, in box coordinates
    pb0 = jnp.einsum("ji,kj->ki", R_b[k0], p_p[k0] - c[k0])                   # (2,3)
    pt = c[:, None, :] + jnp.einsum("nij,kj->nki", R_b, pb0)                  # (n,2,3)
    loc = jnp.einsum("nkji,nkj->nki", R_p, pt - p_p)                           # pad coordinates
    loc0 = jnp.einsum("kji,kj->ki", R_p[k0], pt[k0] - p_p[k0])
    d = loc - loc0
    tang = jnp.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + 1e-30)
    Rrel = jnp.einsum("nkji,njl->nkil", R_p, R_b)                              # R_pad^T R_box
    dR = Rrel @ jnp.swapaxes(Rrel[k0], -1, -2)[None]
    return tang, _angle_about_z(dR)


def local_forces(scn, rec: Records) -> tuple[Array, Array]:
    """Sensed pad forces and torques in the contact frame F_l as seen by each pad
    (R_0l = R_pad R_L_TOOL_j^T): [f_Tx, f_Ty, f_N], shapes (n, 2, 3)."""
    R_p = rec.pad_mat
    R_lt = jnp.stack([frames.R_L_TOOL_LEFT, frames.R_L_TOOL_RIGHT])             # (2,3,3)
    R0l = R_p @ jnp.swapaxes(R_lt, -1, -2)
    f = jnp.einsum("nkji,nkj->nki", R0l, rec.wrench[..., :3])
    t = jnp.einsum("nkji,nkj->nki", R0l, rec.wrench[..., 3:])
    return f, t


def metrics(scn, ref: Reference, rec: Records, mu_true, cfg: RolloutConfig = RolloutConfig()) -> dict:
    """Per-rollout metrics (module docstring) as a dict of JAX scalars (vmappable)."""
    t = ref.t
    k0 = int(round((cfg.t_release + cfg.t_squeeze) / cfg.dt))
    tang, rot = slip_series(scn, rec, k0)
    after = (t >= t[k0])[:, None]
    tang = jnp.where(after, tang, 0.0)
    rot = jnp.where(after, jnp.abs(rot), 0.0)
    started = (tang > cfg.slip_threshold_mm * 1e-3) | (rot > math.radians(cfg.rot_threshold_deg))
    any_started = jnp.any(started)
    first = jnp.argmax(jnp.any(started, axis=1))
    c = rec.box_pos
    R_b = admittance.quat_to_matrix(rec.box_quat)
    post = t >= 0.0
    track = jnp.where(post, jnp.linalg.norm(c - ref.box_c, axis=-1), 0.0)
    rot_err = admittance.rotation_log(jnp.swapaxes(ref.box_R, -1, -2) @ R_b)
    rot_err = jnp.where(post, jnp.linalg.norm(rot_err, axis=-1), 0.0)
    f_loc, t_loc = local_forces(scn, rec)
    mot = ref.in_motion[:, None]
    nmot = jnp.maximum(jnp.sum(ref.in_motion), 1.0)
    fN_sim, fN_mod = jnp.abs(f_loc[..., 2]), jnp.abs(ref.f_model[..., 2])
    max_sim = jnp.max(jnp.where(mot > 0, fN_sim, 0.0), 0)
    max_mod = jnp.max(jnp.where(mot > 0, fN_mod, 0.0), 0)
    med_sim = jnp.sum(mot * fN_sim, 0) / nmot
    med_mod = jnp.sum(mot * fN_mod, 0) / nmot
    eps_max = 100.0 * (max_sim - max_mod) / max_mod
    eps_med = 100.0 * (med_sim - med_mod) / med_mod
    fT = jnp.sqrt(f_loc[..., 0] ** 2 + f_loc[..., 1] ** 2 + 1e-30)
    use = fT / (mu_true * jnp.maximum(fN_sim, 1e-6))
    fN_err = jnp.max(mot * jnp.abs(f_loc[..., 2] - ref.f_model[..., 2]), 0)
    sum_err = jnp.max(mot[:, 0, None] * jnp.abs(jnp.sum(f_loc, 1) - jnp.sum(ref.f_model, 1)), 0)
    hold = (t >= t[k0]) & (t < 0.0)
    lost = (t >= t[k0]) & (jnp.linalg.norm(c - ref.box_c, axis=-1) > cfg.drop_threshold_mm * 1e-3)
    dropped = jnp.any(lost)
    return dict(
        slip_max_mm=1e3 * jnp.max(tang),
        slip_left_max_mm=1e3 * jnp.max(tang[:, 0]),
        slip_right_max_mm=1e3 * jnp.max(tang[:, 1]),
        rot_slip_max_deg=jnp.degrees(jnp.max(rot)),
        slip_end_mm=1e3 * jnp.max(tang[-1]),
        slip_before_motion_mm=1e3 * jnp.max(jnp.where(hold[:, None], tang, 0.0)),
        track_err_max_mm=1e3 * jnp.max(track),
        track_err_end_mm=1e3 * track[-1],
        rot_err_max_deg=jnp.degrees(jnp.max(rot_err)),
        eps_l_max=eps_max[0], eps_r_max=eps_max[1], eps_l_med=eps_med[0], eps_r_med=eps_med[1],
        fN_err_max_l=fN_err[0], fN_err_max_r=fN_err[1],
        sum_force_err_max=jnp.max(sum_err),
        friction_use_max_l=jnp.max(jnp.where(mot[:, 0] > 0, use[:, 0], 0.0)),
        friction_use_max_r=jnp.max(jnp.where(mot[:, 0] > 0, use[:, 1], 0.0)),
        fN_hold_l=jnp.abs(f_loc[k0, 0, 2]), fN_hold_r=jnp.abs(f_loc[k0, 1, 2]),
        qd_c_max=jnp.max(jnp.abs(rec.qd_c)),
        slip_started=any_started,
        slip_started_s=jnp.where(any_started, t[first], jnp.nan),
        dropped=dropped,
        dropped_s=jnp.where(dropped, t[jnp.argmax(lost)], jnp.nan),
    )


def metrics_to_json(m: dict) -> dict:
    """Plain-Python copy of :func:`metrics` output (``slip_started_s`` None if no slip)."""
    out = {}
    for k, v in m.items():
        v = np.asarray(v)
        if v.dtype == bool:
            out[k] = bool(v)
        else:
            x = float(v)
            out[k] = None if not math.isfinite(x) else x
    return out


# ---------------------------------------------------------------------------------------
# Shared pieces of the control loop
# ---------------------------------------------------------------------------------------


def _servo_ctrl(cfg: RolloutConfig, q_ref, qd, j=0, xp=jnp):
    """Position-servo input for simulation sub-step j of a control period: the reference
    at the start of that sub-step, q_ref + j h q_dot_c (the servo force is evaluated at the
    start of the step), plus (kv / kp) q_dot_c, so that the joint torque is
    kp (q_ref - q) + kv (q_dot_c - q_dot)."""
    ratio = xp.asarray(np.asarray(cfg.scene.kv) / np.asarray(cfg.scene.kp))
    u = q_ref + (ratio + j * cfg.scene.timestep) * qd
    return u.reshape(u.shape[:-2] + (12,))


def _wrench_world(sens, site_mat, adr: np.ndarray, pad_mass: np.ndarray, xp=jnp):
    """Sensor data -> (2, 6) world wrenches [f; t] of the pads on the box.

    The force sensor at a pad centre reads the force of the flange on the pad skin,
    f_s = m_pad (a - g) + f_pad_on_box; the accelerometer there reads a - g; both in the
    site frame. So f_pad_on_box = R (f_s - m_pad acc_s); the torque about the site needs no
    correction (the skin's centre of mass is at the site; its angular inertia is ~1e-4 kg m^2).
    """
    rows = []
    for j in range(2):
        R = site_mat[j].reshape(3, 3)
        f = sens[adr[j, 0]:adr[j, 0] + 3] - float(pad_mass[j]) * sens[adr[j, 2]:adr[j, 2] + 3]
        tq = sens[adr[j, 1]:adr[j, 1] + 3]
        rows.append(xp.concatenate([R @ f, R @ tq]))
    return xp.stack(rows)


def _ref_at(ref: Reference, k):
    return jax.tree.map(lambda a: a[k], ref.ctrl)


def _box_force(m_true, support_k):
    return jnp.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]) * (m_true * GRAVITY * support_k)


# ---------------------------------------------------------------------------------------
# C MuJoCo back end
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class RolloutResult:
    """Output of one rollout: reference, records, metrics (JSON-ready) and run info."""

    scn: Any
    plan: Plan
    mu_true: float
    ref: Reference
    rec: Records
    metrics: dict
    wall_s: float
    backend: str
    qpos: np.ndarray | None = None
    """(n, nq) full qpos history (C back end), for videos."""


_ST_TEMPLATE = AdmittanceState.initial(jnp.zeros((2, 6)))
_UNRAVEL_ST = ravel_pytree(_ST_TEMPLATE)[1]
_REF_TEMPLATE = ControlReference(p_d=jnp.zeros((2, 3)), R_d=jnp.zeros((2, 3, 3)),
                                 v_d=jnp.zeros((2, 3)), w_d=jnp.zeros((2, 3)),
                                 f_pd=jnp.zeros(()), z_l=jnp.zeros(3), r_BE=jnp.zeros((2, 3)))
_UNRAVEL_REF = ravel_pytree(_REF_TEMPLATE)[1]


@partial(jax.jit, static_argnames=("adr", "pm", "cfg"))
def _c_step(gains, robots, flat_st, row, sens, site_mat, q, *, adr, pm, cfg):
    """One controller period for the C back end on flat arrays (compiled once)."""
    st = _UNRAVEL_ST(flat_st)
    wrench = _wrench_world(sens, site_mat, np.asarray(adr), np.asarray(pm))
    st1, qd, dh_p = admittance.control_step(gains, robots, st, _UNRAVEL_REF(row), wrench,
                                            q.reshape(2, 6))
    return ravel_pytree(st1)[0], st.q_ref, qd, dh_p


def rollout(scn, plan, mu_true: float | None = None, *, mass: float | None = None,
            com_offset=None, gains: AdmittanceGains = AdmittanceGains(),
            cfg: RolloutConfig = RolloutConfig(), keep_qpos: bool = False,
            progress: Callable[[int, int], None] | None = None) -> RolloutResult:
    """Run ``plan`` in C MuJoCo (true friction ``mu_true``, default the scenario's mu; true
    ``mass`` and ``com_offset`` default the scenario's); returns a :class:`RolloutResult`.
    ``progress(k, n)`` is called every 250 control periods (and at the end)."""
    plan = as_plan(plan)
    mu = float(scn.mu if mu_true is None else mu_true)
    m_true = float(scn.mass if mass is None else mass)
    com = np.asarray(scn.com_offset if com_offset is None else com_offset, dtype=float)
    n = cfg.n_steps(float(plan.t_e))
    ref = jax.jit(reference, static_argnums=(2, 3))(scn, plan, n, cfg)
    model = sim_scene.build_model(scn, mu, mass=m_true, com_offset=com, cfg=cfg.scene)
    idx = sim_scene.scene_index(model)
    data = mujoco.MjData(model)
    ql, qr = start_joints(scn)
    r0, R0 = path.object_pose(scn, jnp.asarray(0.0))
    sim_scene.place(model, data, scn, ql, qr, np.asarray(r0), np.asarray(R0), idx)
    robots = Robots.from_scenario(scn)
    st = AdmittanceState.initial(jnp.stack([jnp.asarray(ql), jnp.asarray(qr)]))
    flat_st = ravel_pytree(st)[0]
    rows = np.asarray(jax.vmap(lambda r: ravel_pytree(r)[0])(ref.ctrl))
    adr = tuple(tuple(int(a) for a in r) for r in idx.sensor_adr)
    pm = tuple(float(x) for x in idx.pad_mass)
    support = np.asarray(ref.support)
    qa = idx.qpos_arm.ravel()
    act = idx.actuator.ravel()
    tcp = idx.tcp_site
    rec = {k: np.zeros((n,) + s) for k, s in (
        ("q", (2, 6)), ("box_pos", (3,)), ("box_quat", (4,)), ("pad_pos", (2, 3)),
        ("pad_mat", (2, 3, 3)), ("wrench", (2, 6)), ("qd_c", (2, 6)), ("dh_p", (6,)))}
    qpos_hist = np.zeros((n, model.nq)) if keep_qpos else None
    box_f = np.zeros(6)
    da = idx.dof_arm.ravel()
    qdd = np.asarray(ref.qdd_d).reshape(n, 12)
    acc, tau = np.zeros(model.nv), np.zeros(model.nv)
    sub = cfg.substeps
    t0 = time.perf_counter()
    for k in range(n):
        q = data.qpos[qa].copy()
        # control from the sensors of the last forward pass (one simulation step old)
        flat_st, q_ref, qd, dh_p = _c_step(gains, robots, flat_st, rows[k],
                                           data.sensordata.copy(), data.site_xmat[tcp].copy(),
                                           q, adr=adr, pm=pm, cfg=cfg)
        q_ref, qd_np = np.asarray(q_ref), np.asarray(qd)
        box_f[2] = m_true * GRAVITY * support[k]
        for j in range(sub):
            data.ctrl[act] = _servo_ctrl(cfg, q_ref, qd_np, j, xp=np)
            if cfg.feedforward:
                acc[da] = qdd[k]
                mujoco.mj_mulM(model, data, tau, acc)
                data.qfrc_applied[da] = tau[da] + data.qfrc_bias[da] - data.qfrc_passive[da]
            data.xfrc_applied[idx.box_body] = box_f
            mujoco.mj_step(model, data)
            if j == 0:
                R_s = data.site_xmat[tcp].reshape(2, 3, 3)
                rec["box_pos"][k] = data.xpos[idx.box_body]
                rec["box_quat"][k] = data.xquat[idx.box_body]
                rec["pad_pos"][k] = data.site_xpos[tcp]
                rec["pad_mat"][k] = R_s
                rec["wrench"][k] = _wrench_world(data.sensordata, R_s, idx.sensor_adr,
                                                 idx.pad_mass, xp=np)
        # the first sub-step's forward pass ran at t_k: the poses and sensors recorded
        # above are those of t_k
        rec["q"][k] = q.reshape(2, 6)
        rec["qd_c"][k] = np.asarray(qd)
        rec["dh_p"][k] = np.asarray(dh_p)
        if keep_qpos:
            qpos_hist[k] = data.qpos
        if progress is not None and (k % 250 == 0 or k == n - 1):
            progress(k + 1, n)
    wall = time.perf_counter() - t0
    records = Records(**{k: jnp.asarray(v) for k, v in rec.items()})
    met = metrics_to_json(jax.jit(metrics, static_argnums=(4,))(scn, ref, records, mu, cfg))
    return RolloutResult(scn=scn, plan=plan, mu_true=mu, ref=ref, rec=records, metrics=met,
                         wall_s=wall, backend="c", qpos=qpos_hist)


# ---------------------------------------------------------------------------------------
# MJX back end
# ---------------------------------------------------------------------------------------


def mjx_setup(scn, cfg: RolloutConfig = RolloutConfig()):
    """(mujoco model, index, mjx model, mjx data at the start pose) for scenario ``scn``."""
    from mujoco import mjx

    model = sim_scene.build_model(scn, cfg=cfg.scene)
    idx = sim_scene.scene_index(model)
    data = mujoco.MjData(model)
    ql, qr = start_joints(scn)
    r0, R0 = path.object_pose(scn, jnp.asarray(0.0))
    sim_scene.place(model, data, scn, ql, qr, np.asarray(r0), np.asarray(R0), idx)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    # float64 quirk (DEPENDENCIES.md): step's output dtypes differ from put_data's
    shapes = jax.eval_shape(mjx.step, mx, dx)
    dx = jax.tree.map(lambda a, s: jnp.asarray(a, dtype=s.dtype), dx, shapes)
    return model, idx, mx, dx


def make_rollout_mjx(scn, n_steps: int, cfg: RolloutConfig = RolloutConfig(),
                     gains: AdmittanceGains = AdmittanceGains()):
    """A pure function f(mu_true, mass, com_offset, plan) -> (Reference, Records) running
    ``n_steps`` control steps in MJX; jit it, or vmap it over any of its arguments.

    The model is the scenario's cell; the true mu, mass and COM offset replace the model's
    fields (:func:`jaxgrasp.sim_scene.box_param_fields`) inside the traced function.
    """
    from mujoco import mjx
    from mujoco.mjx._src import support as mjx_support

    model, idx, mx0, dx0 = mjx_setup(scn, cfg)
    robots = Robots.from_scenario(scn)
    adr, pm = idx.sensor_adr, idx.pad_mass
    qa = jnp.asarray(idx.qpos_arm.ravel())
    act = jnp.asarray(idx.actuator.ravel())
    tcp = jnp.asarray(idx.tcp_site)
    bb = idx.box_body
    da = jnp.asarray(idx.dof_arm.ravel())
    q0 = dx0.qpos[qa].reshape(2, 6)

    def run(mu_true, mass, com_offset, plan: Plan):
        fields = sim_scene.box_param_fields(model, scn, mu_true, mass, com_offset, cfg.scene, xp=jnp)
        mx = mx0.replace(**fields)
        dx = mjx.forward(mx, dx0)
        ref = reference(scn, plan, n_steps, cfg)
        st = AdmittanceState.initial(q0)

        def body(carry, k):
            d, st = carry
            q = d.qpos[qa].reshape(2, 6)
            wrench = _wrench_world(d.sensordata, d.site_xmat[tcp], adr, pm)
            st1, qd, dh_p = admittance.control_step(gains, robots, st, _ref_at(ref, k), wrench, q)
            xfrc = d.xfrc_applied.at[bb].set(_box_force(mass, ref.support[k]))
            rec = None
            for j in range(cfg.substeps):
                ctrl = d.ctrl.at[act].set(_servo_ctrl(cfg, st.q_ref, qd, j))
                d = d.replace(ctrl=ctrl, xfrc_applied=xfrc)
                if cfg.feedforward:
                    acc = jnp.zeros(mx.nv).at[da].set(ref.qdd_d[k].reshape(12))
                    tau = mjx_support.mul_m(mx, d, acc) + d.qfrc_bias - d.qfrc_passive
                    d = d.replace(qfrc_applied=jnp.zeros(mx.nv).at[da].set(tau[da]))
                d = mjx.step(mx, d)
                if j == 0:
                    # the first sub-step's forward pass ran at t_k: these are of t_k
                    rec = Records(q=q, box_pos=d.xpos[bb], box_quat=d.xquat[bb],
                                  pad_pos=d.site_xpos[tcp],
                                  pad_mat=d.site_xmat[tcp].reshape(2, 3, 3),
                                  wrench=_wrench_world(d.sensordata, d.site_xmat[tcp], adr, pm),
                                  qd_c=qd, dh_p=dh_p)
            return (d, st1), rec

        _, rec = jax.lax.scan(body, (dx, st), jnp.arange(n_steps))
        return ref, rec

    return run


def rollout_mjx(scn, plan, mu_true: float | None = None, *, mass: float | None = None,
                com_offset=None, gains: AdmittanceGains = AdmittanceGains(),
                cfg: RolloutConfig = RolloutConfig()) -> RolloutResult:
    """:func:`rollout` in MJX (one world, jitted); same result type."""
    plan = as_plan(plan)
    mu = float(scn.mu if mu_true is None else mu_true)
    m_true = float(scn.mass if mass is None else mass)
    com = jnp.asarray(scn.com_offset if com_offset is None else com_offset, dtype=jnp.float64)
    n = cfg.n_steps(float(plan.t_e))
    run = jax.jit(make_rollout_mjx(scn, n, cfg, gains))
    t0 = time.perf_counter()
    ref, rec = jax.block_until_ready(run(jnp.asarray(mu), jnp.asarray(m_true), com, plan))
    wall = time.perf_counter() - t0
    met = metrics_to_json(jax.jit(metrics, static_argnums=(4,))(scn, ref, rec, mu, cfg))
    return RolloutResult(scn=scn, plan=plan, mu_true=mu, ref=ref, rec=rec, metrics=met,
                         wall_s=wall, backend="mjx")


def batch_metrics_fn(scn, n_steps: int, batched_plan: bool = False,
                     gains: AdmittanceGains = AdmittanceGains(),
                     cfg: RolloutConfig = RolloutConfig()):
    """Jitted f(mu_true (B,), mass (B,), com_offset (B, 2), plan) -> dict of (B,) metrics,
    vmapped MJX rollouts that return only the metrics (no records leave the device: a
    batch of 1024 worlds of a 5 s plan holds ~2.5 GB of records inside the computation).
    ``batched_plan``: the plan's arrays carry the leading axis B. Compile once, call on
    chunks of a fixed size."""
    run = make_rollout_mjx(scn, n_steps, cfg, gains)

    def one(mu, m, com, plan):
        ref, rec = run(mu, m, com, plan)
        return metrics(scn, ref, rec, mu, cfg)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0 if batched_plan else None)))


def rollout_mjx_batch(scn, plans, mu_true, mass, com_offset, *, n_steps: int | None = None,
                      gains: AdmittanceGains = AdmittanceGains(),
                      cfg: RolloutConfig = RolloutConfig()) -> tuple[dict, Reference, Records]:
    """Vmapped MJX rollouts over a batch: ``mu_true`` (B,), ``mass`` (B,), ``com_offset``
    (B, 2) and ``plans`` (a :class:`Plan` whose arrays carry the leading axis B, same N, or
    a single plan shared by all). Returns (metrics dict of (B,) arrays, reference, records).
    ``n_steps`` defaults to the longest plan's rollout."""
    if isinstance(plans, (list, tuple)):
        ps = [as_plan(p) for p in plans]
        plans = Plan(*(jnp.stack([getattr(p, f) for p in ps]) for f in ("t_e", "x", "u")))
    else:
        plans = as_plan(plans) if not isinstance(plans, Plan) else plans
    mu_true = jnp.asarray(mu_true, dtype=jnp.float64)
    B = mu_true.shape[0]
    batched_plan = plans.x.ndim == 3
    if n_steps is None:
        n_steps = cfg.n_steps(float(jnp.max(plans.t_e)))
    run = make_rollout_mjx(scn, n_steps, cfg, gains)

    def one(mu, m, com, plan):
        ref, rec = run(mu, m, com, plan)
        return metrics(scn, ref, rec, mu, cfg), ref, rec

    f = jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0 if batched_plan else None)))
    mass = jnp.broadcast_to(jnp.asarray(mass, dtype=jnp.float64), (B,))
    com_offset = jnp.broadcast_to(jnp.asarray(com_offset, dtype=jnp.float64), (B, 2))
    return f(mu_true, mass, com_offset, plans)


# ---------------------------------------------------------------------------------------
# Plots and video
# ---------------------------------------------------------------------------------------


def plot_rollout(res: RolloutResult, out: str | Path) -> Path:
    """Figs. 14-15 (|f_N| vs |f_T|/mu per pad) and 16-19 (sum of pad forces in F_l, sensed
    vs model) of the paper for one rollout, plus slip and tracking error; saved to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scn, ref, rec = res.scn, res.ref, res.rec
    t = np.asarray(ref.t)
    f_loc, _ = local_forces(scn, rec)
    f_loc, f_mod = np.asarray(f_loc), np.asarray(ref.f_model)
    k0 = int(round((RolloutConfig().t_release + RolloutConfig().t_squeeze) / RolloutConfig().dt))
    tang, rot = (np.asarray(a) for a in slip_series(scn, rec, k0))
    sel = t >= -0.5
    mu = res.mu_true
    fig, ax = plt.subplots(3, 3, figsize=(15, 11))
    for j, name in enumerate(("left", "right")):
        a = ax[0, j]
        fT = np.hypot(f_loc[:, j, 0], f_loc[:, j, 1])
        a.plot(t[sel], np.abs(f_loc[sel, j, 2]), "b", label=r"$|\hat f_{%s,N}|$ sim" % name[0])
        a.plot(t[sel], fT[sel] / mu, color="purple",
               label=r"$|\hat f_{%s,T}|/\mu_{true}$ sim" % name[0])
        a.plot(t[sel], np.abs(f_mod[sel, j, 2]), "k--", label="model $|f_N|$")
        a.plot(t[sel], np.hypot(f_mod[sel, j, 0], f_mod[sel, j, 1]) / mu, "k:",
               label=r"model $|f_T|/\mu_{true}$")
        a.set_title(f"{name} pad: friction cone (Figs. 14-15)")
        a.set_xlabel("t [s]")
        a.set_ylabel("N")
        a.legend(fontsize=7)
    a = ax[0, 2]
    a.plot(t[sel], 1e3 * tang[sel, 0], label="left tangential slip [mm]")
    a.plot(t[sel], 1e3 * tang[sel, 1], label="right tangential slip [mm]")
    a.plot(t[sel], np.degrees(rot[sel, 0]), "--", label="left rotation [deg]")
    a.plot(t[sel], np.degrees(rot[sel, 1]), "--", label="right rotation [deg]")
    a.set_title(f"slip relative to the pads (mu_true = {mu:.3g})")
    a.set_xlabel("t [s]")
    a.legend(fontsize=7)
    labels = [r"$f_{l,Tx}+f_{r,Tx}$", r"$f_{l,Ty}+f_{r,Ty}$", r"$f_{l,N}+f_{r,N}$"]
    for i in range(3):
        a = ax[1, i]
        a.plot(t[sel], f_loc[sel, 0, i] + f_loc[sel, 1, i], label="sim (sensed)")
        a.plot(t[sel], f_mod[sel, 0, i] + f_mod[sel, 1, i], "k--", label="model")
        a.set_title(labels[i] + " in $F_l$ (Figs. 16-19)")
        a.set_xlabel("t [s]")
        a.set_ylabel("N")
        a.legend(fontsize=7)
    c = np.asarray(rec.box_pos)
    err = np.linalg.norm(c - np.asarray(ref.box_c), axis=-1)
    a = ax[2, 0]
    a.plot(t[sel], 1e3 * err[sel])
    a.set_title("box tracking error [mm]")
    a.set_xlabel("t [s]")
    a = ax[2, 1]
    for j, name in enumerate(("left", "right")):
        a.plot(t[sel], f_loc[sel, j, 2], label=f"{name} $f_N$ sim")
        a.plot(t[sel], f_mod[sel, j, 2], "--", label=f"{name} $f_N$ model")
    a.set_title("normal forces (signed, $F_l$)")
    a.legend(fontsize=7)
    a = ax[2, 2]
    a.plot(t, np.asarray(ref.f_p), "k--", label="desired $f_p$")
    dhp = np.asarray(rec.dh_p)
    a.plot(t, np.asarray(ref.f_p) - np.einsum("ni,ni->n", dhp[:, :3], np.asarray(ref.ctrl.z_l)),
           label="sensed $f_p = V^\\dagger h$ (z_l)")
    a.set_title("internal force (whole rollout, squeeze-up included)")
    a.legend(fontsize=7)
    m = res.metrics
    fig.suptitle(f"{scn.name}: rollout ({res.backend}), slip {m['slip_max_mm']:.3g} mm, "
                 f"track {m['track_err_max_mm']:.3g} mm, eps_l max/med {m['eps_l_max']:.1f}/"
                 f"{m['eps_l_med']:.1f} %, eps_r {m['eps_r_max']:.1f}/{m['eps_r_med']:.1f} %")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


_RENDER_SCRIPT = r"""
import sys, numpy as np, mujoco
xml, npz, out, fps = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
m = mujoco.MjModel.from_xml_path(xml)
d = mujoco.MjData(m)
qpos = np.load(npz)["qpos"]
r = mujoco.Renderer(m, 360, 480)
cam = mujoco.MjvCamera()
cam.lookat[:] = [0.0, 0.0, 0.7]; cam.distance = 2.6; cam.azimuth = 90.0; cam.elevation = -15.0
frames = []
for q in qpos:
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    r.update_scene(d, camera=cam)
    frames.append(r.render().copy())
def write_gif(path):
    from PIL import Image
    ims = [Image.fromarray(f) for f in frames]
    ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)
if out.lower().endswith(".gif"):
    write_gif(out)
    print("written", out)
    sys.exit(0)
try:
    import imageio.v2 as iio
    iio.mimsave(out, frames, fps=fps)
    print("written", out)
    sys.exit(0)
except Exception as e:
    err = f"imageio: {e}"
import shutil, subprocess
if shutil.which("ffmpeg"):
    h, w = frames[0].shape[:2]
    p = subprocess.Popen(["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt",
                          "rgb24", "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt",
                          "yuv420p", out], stdin=subprocess.PIPE)
    p.communicate(np.stack(frames).tobytes())
    if p.returncode == 0:
        print("written", out)
        sys.exit(0)
gif = out.rsplit(".", 1)[0] + ".gif"
write_gif(gif)
print("NOENCODER", gif, err)
sys.exit(3)
"""


def render_video(res: RolloutResult, out: str | Path, fps: float = 30.0) -> tuple[bool, str]:
    """Render the rollout offscreen (``mujoco.Renderer``), trying MUJOCO_GL = egl, then
    osmesa, each in a subprocess; returns (success, message)."""
    if res.qpos is None:
        return False, "no qpos history (run rollout(..., keep_qpos=True))"
    cfg = RolloutConfig()
    every = max(1, int(round(1.0 / (fps * cfg.dt))))
    with tempfile.TemporaryDirectory() as tmp:
        xml = Path(tmp) / "cell.xml"
        xml.write_text(sim_scene.scene_xml(res.scn, res.mu_true, cfg=cfg.scene))
        npz = Path(tmp) / "qpos.npz"
        np.savez(npz, qpos=res.qpos[::every])
        errors = []
        for backend in ("egl", "osmesa"):
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            p = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT, str(xml), str(npz), str(out),
                                str(1.0 / (every * cfg.dt))], env=env, capture_output=True,
                               text=True, timeout=600)
            if p.returncode == 0 and Path(out).exists():
                return True, f"video written with MUJOCO_GL={backend}: {out}"
            if p.returncode == 3 and "NOENCODER" in p.stdout:
                gif = p.stdout.split("NOENCODER", 1)[1].split()[0]
                return False, (f"rendered with MUJOCO_GL={backend}, but no MP4 encoder here "
                               f"(neither imageio nor ffmpeg is installed): wrote {gif} instead")
            errors.append(f"{backend}: {(p.stderr or p.stdout).strip().splitlines()[-1:]}")
    return False, "no OpenGL backend for mujoco.Renderer on this machine (" + "; ".join(errors) + ")"


# ---------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    from jaxgrasp.scenario import ScenarioError, bundled_path, load_scenario

    ap = argparse.ArgumentParser(prog="python -m jaxgrasp.rollout", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", help="scenario TOML file or bundled name (3D1, 3D2, 6D1, 6D2)")
    ap.add_argument("--plan", required=True, help="plan JSON from python -m jaxgrasp.solve --json")
    ap.add_argument("--mu-true", type=float, default=None, help="true friction (default: scenario mu)")
    ap.add_argument("--mass", type=float, default=None, help="true box mass, kg")
    ap.add_argument("--com-offset", type=float, nargs=2, default=None, help="true [e_x, e_y], m")
    ap.add_argument("--backend", choices=("c", "mjx"), default="c")
    ap.add_argument("--json", dest="json_out", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--video", default=None)
    ap.add_argument("--force", action="store_true",
                    help="run a plan whose recorded status is not converged or that was made for "
                         "another scenario (with a warning)")
    args = ap.parse_args(argv)
    try:
        p = Path(args.scenario)
        scn = load_scenario(p if p.is_file() else bundled_path(args.scenario))
        rec = read_plan_json(args.plan)
        bad = plan_mismatches(rec, scn)
        if bad and not args.force:
            raise ValueError(f"{args.plan}: {'; '.join(bad)} (--force runs it anyway)")
        try:
            plan = as_plan(rec)
        except ValueError as exc:
            raise ValueError(f"{args.plan}: {exc}") from None
        if args.mu_true is not None and not (math.isfinite(args.mu_true) and args.mu_true > 0):
            raise ValueError(f"--mu-true {args.mu_true}: must be a finite number > 0")
        if args.mass is not None and not (math.isfinite(args.mass) and args.mass > 0):
            raise ValueError(f"--mass {args.mass}: must be a finite number > 0")
        if args.com_offset is not None and not all(math.isfinite(v) for v in args.com_offset):
            raise ValueError(f"--com-offset {args.com_offset}: must be finite")
    except (ScenarioError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if bad:
        print(f"warning: {args.plan}: {'; '.join(bad)}; running it (--force)", file=sys.stderr)
    kw = dict(mass=args.mass, com_offset=args.com_offset)
    if args.backend == "c":
        def bar(k, n):
            fill = int(30 * k / n)
            sys.stderr.write(f"\r[{'#' * fill}{'.' * (30 - fill)}] {k}/{n} control periods")
            sys.stderr.write("\n" if k == n else "")
            sys.stderr.flush()

        res = rollout(scn, plan, args.mu_true, keep_qpos=bool(args.video), progress=bar, **kw)
    else:
        res = rollout_mjx(scn, plan, args.mu_true, **kw)
    m = res.metrics
    rec = {"scenario": scn.name, "backend": res.backend, "mu_true": res.mu_true,
           "mu_plan": float(scn.mu), "mu_star": float(scn.mu_star), "t_e": float(res.plan.t_e),
           "wall_s": res.wall_s, **m}
    for k in ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_l_med",
              "eps_r_max", "eps_r_med", "slip_started_s", "dropped", "dropped_s"):
        print(f"  {k:<20s} {m[k]}")
    print(f"  simulated {float(res.ref.t[-1] - res.ref.t[0]):.2f} s in {res.wall_s:.2f} s ({res.backend})")
    try:
        if args.json_out:
            Path(args.json_out).write_text(json.dumps(rec, indent=2))
        if args.plot:
            plot_rollout(res, args.plot)
    except OSError as exc:
        print(f"error: {exc.filename}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.video:
        if res.qpos is None:
            print("--video needs the C back end", file=sys.stderr)
        else:
            ok, msg = render_video(res, args.video)
            print(msg, file=sys.stderr if not ok else sys.stdout)
    return 0


__all__ = [
    "Plan",
    "as_plan",
    "read_plan_json",
    "plan_mismatches",
    "static_plan",
    "RolloutConfig",
    "Reference",
    "Records",
    "RolloutResult",
    "reference",
    "start_joints",
    "pad_poses_fk",
    "slip_series",
    "local_forces",
    "metrics",
    "metrics_to_json",
    "rollout",
    "mjx_setup",
    "make_rollout_mjx",
    "rollout_mjx",
    "rollout_mjx_batch",
    "batch_metrics_fn",
    "plot_rollout",
    "render_video",
    "main",
]

if __name__ == "__main__":
    sys.exit(main())

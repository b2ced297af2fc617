"""Metrics of a rollout: slip at the pads, tracking, force accuracy (eqs. 36-38).

Slip is measured from the time the support is fully released, forces over the motion
0 <= t <= t_e. ``slip_max_mm`` is the largest tangential displacement, in the pad plane, of
the box point that sat at a pad centre when the support was released, relative to that
pad's skin (the body carrying the contact spheres: rigid in the pad plane, so the metric
holds no pad deflection, and the spheres are welded to it, so no rolling either; the
skin's normal slide and tilt do not move the pad centre tangentially). It is relative
sliding at the contacts, in two parts: friction-limited sliding (mu_true below the need)
and a floor that does not depend on mu, the drift of MuJoCo's velocity-level soft friction
under the accelerations of the motion (:mod:`jaxgrasp.sim.scene`; measured in
``benchmarks/results/``: about 0.36 mm on 3D1 const at any mu).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.model import frames
from jaxgrasp.sim import admittance
from jaxgrasp.sim.admittance import Robots
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.records import Records
from jaxgrasp.sim.reference import Reference


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Metrics:
    """Per-rollout metrics; JAX scalars (a leading batch axis under vmap)."""

    slip_max_mm: Float[Array, "*b"]
    """mm, largest tangential slip of the box on either pad since the release."""
    slip_left_max_mm: Float[Array, "*b"]
    """mm, the same on the left pad."""
    slip_right_max_mm: Float[Array, "*b"]
    """mm, the same on the right pad."""
    rot_slip_max_deg: Float[Array, "*b"]
    """deg, largest rotation of the box relative to a pad about its normal."""
    slip_end_mm: Float[Array, "*b"]
    """mm, tangential slip at the last instant (larger pad)."""
    slip_before_motion_mm: Float[Array, "*b"]
    """mm, largest slip between the release and the motion start."""
    track_err_max_mm: Float[Array, "*b"]
    """mm, largest distance of the box centre from its planned position (t >= 0)."""
    track_err_end_mm: Float[Array, "*b"]
    """mm, that distance at the last instant."""
    rot_err_max_deg: Float[Array, "*b"]
    """deg, largest angle between the box orientation and the planned one (t >= 0)."""
    eps_l_max: Float[Array, "*b"]
    """%, eq. 36: left pad, max |f_N| sensed vs model over the motion."""
    eps_r_max: Float[Array, "*b"]
    """%, eq. 36: right pad."""
    eps_l_med: Float[Array, "*b"]
    """%, eq. 37: left pad, time-mean |f_N| sensed vs model over the motion."""
    eps_r_med: Float[Array, "*b"]
    """%, eq. 37: right pad."""
    fN_err_max_l: Float[Array, "*b"]
    """N, largest |f_N,sensed - f_N,model| of the left pad over the motion."""
    fN_err_max_r: Float[Array, "*b"]
    """N, the same for the right pad."""
    sum_force_err_max: Float[Array, "*b"]
    """N, largest error of the summed pad forces in F_l (any axis) over the motion."""
    friction_use_max_l: Float[Array, "*b"]
    """largest |f_T| / (mu_true |f_N|) of the left pad over the motion (1: at the cone)."""
    friction_use_max_r: Float[Array, "*b"]
    """the same for the right pad."""
    fN_hold_l: Float[Array, "*b"]
    """N, sensed |f_N| of the left pad at the release."""
    fN_hold_r: Float[Array, "*b"]
    """N, the same for the right pad."""
    qd_c_max: Float[Array, "*b"]
    """rad/s, largest commanded joint speed."""
    slip_started: jax.Array
    """whether the slip passed ``slip_threshold_mm`` or the rotation ``rot_threshold_deg``."""
    slip_started_s: Float[Array, "*b"]
    """s, first time it did (NaN if never; None in JSON)."""
    dropped: jax.Array
    """whether the box centre came ``drop_threshold_mm`` from the plan after the release
    (then the slip figures only measure the fall)."""
    dropped_s: Float[Array, "*b"]
    """s, first time it did (NaN if never; None in JSON)."""

    def to_json(self) -> dict:
        """Plain-Python copy: floats, bools, None for NaN (one rollout, no batch axis); keys
        sorted, as the rollout JSON files have always had them."""
        out = {}
        for name in sorted(f.name for f in dataclasses.fields(self)):
            v = np.asarray(getattr(self, name))
            if v.dtype == bool:
                out[name] = bool(v)
            else:
                x = float(v)
                out[name] = None if not math.isfinite(x) else x
        return out

    def as_dict(self) -> dict:
        """The fields by name, arrays as they are (batched metrics stay batched)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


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


def metrics(scn, ref: Reference, rec: Records, mu_true, cfg: RolloutConfig = RolloutConfig()) -> "Metrics":
    """The :class:`Metrics` of one rollout (JAX scalars; jit- and vmappable)."""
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
    return Metrics(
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


def metrics_to_json(m: "Metrics | dict") -> dict:
    """Plain-Python copy of :func:`metrics` output (``slip_started_s`` None if no slip)."""
    return (m if isinstance(m, Metrics) else Metrics(**m)).to_json()


_metrics_jit = jax.jit(metrics, static_argnums=(4,))


def metrics_json(scn, ref: Reference, rec: Records, mu_true, cfg: RolloutConfig = RolloutConfig()) -> dict:
    """:func:`metrics` of one rollout (jitted) as plain Python, as a result carries them."""
    return _metrics_jit(scn, ref, rec, mu_true, cfg).to_json()


__all__ = ["Metrics", "metrics", "metrics_json", "metrics_to_json", "pad_poses_fk", "slip_series", "local_forces"]

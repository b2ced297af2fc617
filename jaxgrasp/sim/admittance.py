"""Admittance control of the two arms (paper section 4, eqs. 31-34), pure JAX.

One control step (500 Hz in the paper and here) for both robots at once (leading axis 2:
[left, right]):

1. the measured pad wrenches h_{l,r} = [f_l; t_l; f_r; t_r] (N, N m, in F_0, torques about
   the pad centres E_j) give the actual internal wrench h_p = V^dagger h_{l,r} (eq. 9),
   with r_BE_j from the *desired* object pose (the robots do not measure the box);
2. the internal-wrench error Delta h_p = h_pd - h_p, h_pd = [f_pd z_l; 0], is shared out to
   the robots along the internal directions, Delta h_{l,r} = V Delta h_p (eq. 5-8): the left
   pad gets +Delta f_p, the right one -Delta f_p (docs/model.md: the left pad pushes along +z_l);
3. per robot, in the frame of its desired end-effector pose (F_j of the paper), the
   admittance (eq. 31) with the rotational stiffness K'_r = 2 (eta I - S(eps))^T K_r of
   eq. (32) is integrated one step:

       M_t dr'' + D_t dr' + K_t dr = Delta f_j,   M_r dw' + D_r dw + K'_r eps = Delta t_j,

   dr = r_Ec - r_Ed, dw = omega_c - omega_d (both in the desired frame), eps, eta the vector
   and scalar parts of Q_cd = quat(R_d^T R_c), d/dt Q_cd = 1/2 [0; dw] (x) Q_cd. The
   translational part is integrated implicitly in D_t and K_t (unconditionally stable), the
   rotational part implicitly in D_r;
4. the commanded pad (TCP) twist xi_c = [v_d + omega_d x R_d dr + R_d dr'; omega_d + R_d dw]
   becomes a flange twist and, in base frame j, joint velocities q_dot_c = J(q)^-1 xi_c with
   J at the measured joints (eq. 34). ``pose_gain`` > 0 adds a closed-loop inverse
   kinematics term pose_gain * (pose_c - pose(q)) to xi_c (not in the paper, off by default);
5. the robots' own controllers integrate q_dot_c into a joint reference q_ref (as a UR
   ``speedj`` servo does), which the simulated joint servos track.

Gains (eq. 33): M_t = diag(200, 200, 50) kg, M_r = 15 I kg m^2, D_t = diag(2400, 2400,
3600) N s/m, D_r = 1200 I N m s/rad, K_t = diag(500, 500, 100) N/m, K_r = 400 I N m/rad,
the third axis being the tool z (contact normal).

Everything is jit- and vmap-able (a batch of worlds maps over the leading axes of the state,
reference and measurements).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model import frames, grasp, kinematics


# ---------------------------------------------------------------------------------------
# Quaternions (w, x, y, z)
# ---------------------------------------------------------------------------------------

def quat_mul(a: Float[Array, "*b 4"], b: Float[Array, "*b 4"]) -> Float[Array, "*b 4"]:
    """Hamilton product a (x) b."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - jnp.sum(av * bv, -1, keepdims=True)
    v = aw * bv + bw * av + jnp.cross(av, bv)
    return jnp.concatenate([w, v], -1)


def quat_to_matrix(q: Float[Array, "*b 4"]) -> Float[Array, "*b 3 3"]:
    """Rotation matrix of a unit quaternion."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_exp(phi: Float[Array, "*b 3"]) -> Float[Array, "*b 4"]:
    """Unit quaternion of the rotation vector phi (rad), NaN-safe at phi = 0."""
    th2 = jnp.sum(phi * phi, -1, keepdims=True)
    small = th2 < 1e-16
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    half = 0.5 * th
    k = jnp.where(small, 0.5 - th2 / 48.0, jnp.sin(half) / th)
    w = jnp.where(small, 1.0 - th2 / 8.0, jnp.cos(half))
    return jnp.concatenate([w, k * phi], -1)


def rotation_log(R: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """Rotation vector of R (rad), NaN-safe near the identity (angles below pi)."""
    c = jnp.clip(0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0), -1.0, 1.0)
    vee = 0.5 * jnp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                           R[..., 1, 0] - R[..., 0, 1]], -1)
    s = jnp.sqrt(jnp.sum(vee * vee, -1))
    small = s < 1e-9
    th = jnp.arctan2(s, c)
    k = jnp.where(small, 1.0, th / jnp.where(small, 1.0, s))
    return k[..., None] * vee


# ---------------------------------------------------------------------------------------
# Gains, state, reference
# ---------------------------------------------------------------------------------------

@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdmittanceGains:
    """Admittance matrices (diagonals, tool axes x, y, z = normal) and loop settings."""

    M_t: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([200.0, 200.0, 50.0]))
    """kg, translational virtual inertia (eq. 33a)."""
    M_r: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([15.0, 15.0, 15.0]))
    """kg m^2, rotational virtual inertia (eq. 33b)."""
    D_t: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([2400.0, 2400.0, 3600.0]))
    """N s/m, translational damping (eq. 33c)."""
    D_r: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([1200.0, 1200.0, 1200.0]))
    """N m s/rad, rotational damping (eq. 33d)."""
    K_t: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([500.0, 500.0, 100.0]))
    """N/m, translational stiffness (eq. 33e)."""
    K_r: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.array([400.0, 400.0, 400.0]))
    """N m/rad, rotational stiffness (eq. 33f)."""
    dt: Float[Array, ""] = dataclasses.field(default_factory=lambda: jnp.array(0.002))
    """s, control period (500 Hz)."""
    pose_gain: Float[Array, ""] = dataclasses.field(default_factory=lambda: jnp.array(100.0))
    """1/s, closed-loop IK gain on the commanded pose (0: eq. 34 as in the paper, which lets
    the integration error of q_dot_c drift the pads by millimetres over a motion)."""
    ik_on_reference: Float[Array, ""] = dataclasses.field(default_factory=lambda: jnp.array(1.0))
    """1: J and the closed-loop IK use the servo reference q_ref (the robot's target joints,
    as the UR controller reports them); 0: the measured joints (eq. 34 literally)."""
    torque_weight: Float[Array, "3"] = dataclasses.field(default_factory=lambda: jnp.ones(3))
    """weights of the torque error of each robot about its tool x, y, z (normal) axes
    (ones: the paper's scheme; [0, 0, 1]: torsion only; zeros: force-only admittance)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdmittanceState:
    """Controller state of both robots ([left, right] on the leading axis)."""

    dr: Float[Array, "*b 2 3"]
    """m, r_Ec - r_Ed in the desired tool frame."""
    dr_dot: Float[Array, "*b 2 3"]
    """m/s, its rate."""
    q_cd: Float[Array, "*b 2 4"]
    """unit quaternion (w, x, y, z) of R_d^T R_c."""
    dw: Float[Array, "*b 2 3"]
    """rad/s, omega_c - omega_d in the desired tool frame."""
    q_ref: Float[Array, "*b 2 6"]
    """rad, joint reference of the servos (integral of the commanded joint velocities)."""

    @staticmethod
    def initial(q: Float[ArrayLike, "*b 2 6"]) -> "AdmittanceState":
        """Zero admittance offsets, servo reference at the measured joints q."""
        q = jnp.asarray(q, dtype=jnp.float64)
        z3 = jnp.zeros(q.shape[:-1] + (3,))
        quat = jnp.zeros(q.shape[:-1] + (4,)).at[..., 0].set(1.0)
        return AdmittanceState(dr=z3, dr_dot=z3, q_cd=quat, dw=z3, q_ref=q)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControlReference:
    """Desired quantities at one control instant (all in F_0)."""

    p_d: Float[Array, "*b 2 3"]
    """m, desired pad centres E_jd."""
    R_d: Float[Array, "*b 2 3 3"]
    """desired tool (pad) axes."""
    v_d: Float[Array, "*b 2 3"]
    """m/s, desired pad-centre velocities."""
    w_d: Float[Array, "*b 2 3"]
    """rad/s, desired angular velocities."""
    f_pd: Float[Array, "*b"]
    """N, desired internal force f_p."""
    z_l: Float[Array, "*b 3"]
    """contact normal z_l of the desired object pose."""
    r_BE: Float[Array, "*b 2 3"]
    """m, r_BE_l, r_BE_r of the desired object pose."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Robots:
    """Fixed data of the two arms: base poses in F_0 and the pad thickness."""

    R_base: Float[Array, "2 3 3"]
    """orientations of the left and right robot bases in F_0."""
    p_base: Float[Array, "2 3"]
    """m, positions of the robot bases in F_0."""
    pad_offset: Float[Array, ""]
    """m, flange to pad centre along the tool z."""

    @staticmethod
    def from_scenario(scn) -> "Robots":
        R = jnp.stack([frames.rotation_rpy(scn.left_base_rpy), frames.rotation_rpy(scn.right_base_rpy)])
        p = jnp.stack([scn.left_base_xyz, scn.right_base_xyz])
        return Robots(R_base=R, p_base=p, pad_offset=jnp.asarray(scn.pad_offset))


# ---------------------------------------------------------------------------------------
# The control law
# ---------------------------------------------------------------------------------------

def _mv(M, v):
    return jnp.einsum("...ij,...j->...i", M, v)


def _mtv(M, v):
    return jnp.einsum("...ji,...j->...i", M, v)


def internal_wrench_error(
    ref: ControlReference, wrench: Float[Array, "*b 2 6"]
) -> tuple[Float[Array, "*b 6"], Float[Array, "*b 2 6"]]:
    """(Delta h_p, Delta h_{l,r}): internal-wrench error (eq. 9) and its share per robot.

    ``wrench``: measured [f_j; t_j] of each pad on the box (F_0, torque about E_j).
    Delta h_p = [f_pd z_l; 0] - V^dagger h_{l,r}; Delta h_{l,r} = V Delta h_p.
    """
    r_l, r_r = ref.r_BE[..., 0, :], ref.r_BE[..., 1, :]
    h = wrench.reshape(wrench.shape[:-2] + (12,))
    h_p = _mv(grasp.internal_pinv(r_l, r_r), h)
    fpd = jnp.asarray(ref.f_pd)[..., None] * ref.z_l
    dh_p = jnp.concatenate([fpd, jnp.zeros_like(fpd)], -1) - h_p
    dh = _mv(grasp.internal_basis(r_l, r_r), dh_p).reshape(dh_p.shape[:-1] + (2, 6))
    return dh_p, dh


def admittance_update(
    gains: AdmittanceGains, st: AdmittanceState, df: Float[Array, "*b 2 3"],
    dt_: Float[Array, "*b 2 3"]
) -> AdmittanceState:
    """One step of eq. (31)-(32) in the desired frames (force df, torque dt_ there)."""
    h = gains.dt
    M, D, K = gains.M_t, gains.D_t, gains.K_t
    v1 = (M * st.dr_dot + h * (df - K * st.dr)) / (M + h * D + h * h * K)
    x1 = st.dr + h * v1
    eta, eps = st.q_cd[..., :1], st.q_cd[..., 1:]
    # K'_r eps = 2 (eta I - S(eps))^T K_r eps = 2 (eta I + S(eps)) K_r eps   (eq. 32)
    Ke = gains.K_r * eps
    k_eps = 2.0 * (eta * Ke + jnp.cross(eps, Ke))
    w1 = (gains.M_r * st.dw + h * (dt_ - k_eps)) / (gains.M_r + h * gains.D_r)
    q1 = quat_mul(quat_exp(h * w1), st.q_cd)
    q1 = q1 / jnp.linalg.norm(q1, axis=-1, keepdims=True)
    return dataclasses.replace(st, dr=x1, dr_dot=v1, q_cd=q1, dw=w1)


def commanded_twist(
    ref: ControlReference, st: AdmittanceState
) -> tuple[Float[Array, "*b 2 3"], Float[Array, "*b 2 3 3"], Float[Array, "*b 2 3"], Float[Array, "*b 2 3"]]:
    """Commanded pad pose (p_c, R_c) and twist (v_c, omega_c) in F_0."""
    off = _mv(ref.R_d, st.dr)
    p_c = ref.p_d + off
    R_c = ref.R_d @ quat_to_matrix(st.q_cd)
    v_c = ref.v_d + jnp.cross(ref.w_d, off) + _mv(ref.R_d, st.dr_dot)
    w_c = ref.w_d + _mv(ref.R_d, st.dw)
    return p_c, R_c, v_c, w_c


def flange_pose(robots: Robots, q: Float[Array, "*b 2 6"]) -> tuple[Array, Array]:
    """(R, p) of both flanges in F_0 from the measured joints (DH forward kinematics)."""
    T = kinematics.forward_kinematics(q)
    R = robots.R_base @ T[..., :3, :3]
    p = _mv(robots.R_base, T[..., :3, 3]) + robots.p_base
    return R, p


def joint_velocity_command(
    robots: Robots, q: Float[Array, "*b 2 6"], p_c, R_c, v_c, w_c, pose_gain=0.0
) -> Float[Array, "*b 2 6"]:
    """q_dot_c = J(q)^-1 xi_c (eq. 34), xi_c the flange twist of the commanded pad twist."""
    R_f, p_f = flange_pose(robots, q)
    z_f = R_f[..., :, 2]
    p_tcp = p_f + robots.pad_offset * z_f
    v = v_c + pose_gain * (p_c - p_tcp)
    w = w_c + pose_gain * rotation_log(R_c @ jnp.swapaxes(R_f, -1, -2))
    v_f = v + jnp.cross(w, p_f - p_tcp)
    xi = jnp.concatenate([_mtv(robots.R_base, v_f), _mtv(robots.R_base, w)], -1)
    J = kinematics.jacobian(q)
    return jnp.linalg.solve(J, xi[..., None])[..., 0]


def control_step(
    gains: AdmittanceGains, robots: Robots, st: AdmittanceState, ref: ControlReference,
    wrench: Float[Array, "*b 2 6"], q: Float[Array, "*b 2 6"]
) -> tuple[AdmittanceState, Float[Array, "*b 2 6"], Float[Array, "*b 6"]]:
    """One 500 Hz step: (new state, commanded joint velocities q_dot_c (rad/s), Delta h_p).

    ``wrench``: measured pad-on-box wrenches [f_j; t_j] in F_0 (torques about E_j);
    ``q``: measured joint angles. The new state's ``q_ref`` = q_ref + dt q_dot_c is the
    servo reference for the next period.
    """
    dh_p, dh = internal_wrench_error(ref, wrench)
    df = _mtv(ref.R_d, dh[..., :3])
    dt_ = _mtv(ref.R_d, dh[..., 3:]) * gains.torque_weight
    st1 = admittance_update(gains, st, df, dt_)
    p_c, R_c, v_c, w_c = commanded_twist(ref, st1)
    w = gains.ik_on_reference
    q_ik = w * st.q_ref + (1.0 - w) * q
    qd = joint_velocity_command(robots, q_ik, p_c, R_c, v_c, w_c, gains.pose_gain)
    st1 = dataclasses.replace(st1, q_ref=st.q_ref + gains.dt * qd)
    return st1, qd, dh_p


__all__ = [
    "AdmittanceGains",
    "AdmittanceState",
    "ControlReference",
    "Robots",
    "quat_mul",
    "quat_to_matrix",
    "quat_exp",
    "rotation_log",
    "internal_wrench_error",
    "admittance_update",
    "commanded_twist",
    "flange_pose",
    "joint_velocity_command",
    "control_step",
]

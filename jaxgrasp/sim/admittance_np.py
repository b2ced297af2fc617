"""The admittance control period of :mod:`jaxgrasp.sim.admittance` in NumPy, for the C back end.

Why: the C MuJoCo loop calls the controller once per 2 ms period from Python, where a jitted
JAX call costs far more than the few small matrix products of the law; here a period is a
few NumPy operations on (2, ...) arrays, [left, right] (``benchmarks/rollout_speed.py``).

The law, the frames and the order of the steps are those of
:func:`jaxgrasp.sim.admittance.control_step` (eqs. 31-34 of the paper; see that module for
the derivation), float64 throughout; ``tests/test_sim_admittance_np.py`` holds the two equal
to rounding on recorded sensor data. What depends only on the plan (the desired pad poses
and twists, V^dagger and V of eqs. 8-9, the desired internal wrench, the rotation of the
wrench error into the desired tool frames) is tabulated once per rollout for every control
period, vectorised; a period then reads the sensors, updates the admittance state in place
and returns the joint velocity command. The JAX version stays for MJX.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from jaxgrasp.model.kinematics import _CA, _SA, UR10E_A, UR10E_D
from jaxgrasp.sim.admittance import AdmittanceGains, ControlReference, Robots

try:  # the gufunc behind np.linalg.solve, without its per-call error-state set-up
    from numpy.linalg._umath_linalg import solve as _gesv

    def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _gesv(A, b, signature="dd->d")
except ImportError:  # pragma: no cover
    _solve = np.linalg.solve


def _bilinear(terms: dict[tuple[int, int, int], int], n_a: int, n_b: int, n_out: int) -> np.ndarray:
    """(n_a n_b, n_out) C with out_i = sum_jk C[j n_b + k, i] a_j b_k: a bilinear map of two
    small vectors as one matrix product of their outer product."""
    C = np.zeros((n_a * n_b, n_out))
    for (i, j, k), c in terms.items():
        C[j * n_b + k, i] += c
    return C


_HAMILTON = _bilinear({
    (0, 0, 0): 1, (0, 1, 1): -1, (0, 2, 2): -1, (0, 3, 3): -1,
    (1, 0, 1): 1, (1, 1, 0): 1, (1, 2, 3): 1, (1, 3, 2): -1,
    (2, 0, 2): 1, (2, 2, 0): 1, (2, 3, 1): 1, (2, 1, 3): -1,
    (3, 0, 3): 1, (3, 3, 0): 1, (3, 1, 2): 1, (3, 2, 1): -1}, 4, 4, 4)
"""a (x) b = outer(a, b) @ _HAMILTON (quaternions w, x, y, z)."""

_QUAT_MAT = _bilinear({
    (0, 2, 2): -2, (0, 3, 3): -2, (1, 1, 2): 2, (1, 0, 3): -2, (2, 1, 3): 2, (2, 0, 2): 2,
    (3, 1, 2): 2, (3, 0, 3): 2, (4, 1, 1): -2, (4, 3, 3): -2, (5, 2, 3): 2, (5, 0, 1): -2,
    (6, 1, 3): 2, (6, 0, 2): -2, (7, 2, 3): 2, (7, 0, 1): 2, (8, 1, 1): -2, (8, 2, 2): -2}, 4, 4, 9)
_QUAT_MAT0 = np.eye(3).reshape(9)
"""R(q).reshape(9) = outer(q, q) @ _QUAT_MAT + _QUAT_MAT0 for a unit quaternion q."""

_LOG = np.zeros((9, 4))
_LOG[[0, 4, 8], 0] = 1.0
_LOG[7, 1], _LOG[5, 1], _LOG[2, 2], _LOG[6, 2], _LOG[3, 3], _LOG[1, 3] = 0.5, -0.5, 0.5, -0.5, 0.5, -0.5
"""R.reshape(9) @ _LOG = [trace R, vee(R - R^T) / 2]."""


_I1 = np.array([1, 2, 0], dtype=np.intp)
_I2 = np.array([2, 0, 1], dtype=np.intp)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (as ``jnp.cross``: a1 b2 - a2 b1, ...)."""
    return a.take(_I1, -1) * b.take(_I2, -1) - a.take(_I2, -1) * b.take(_I1, -1)


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) skew(v), skew(a) @ b = a x b."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def internal_tables(r_BE: Float[np.ndarray, "n 2 3"]) -> tuple[np.ndarray, np.ndarray]:
    """(V^dagger (n, 6, 12), V (n, 12, 6)) of eqs. (8)-(9) (as :func:`jaxgrasp.model.grasp.internal_pinv`
    and :func:`jaxgrasp.model.grasp.internal_basis`) for the contact offsets r_BE_l, r_BE_r (m)."""
    n = r_BE.shape[0]
    Sl, Sr = _skew(r_BE[:, 0]), _skew(r_BE[:, 1])
    I = np.broadcast_to(np.eye(3), (n, 3, 3))
    Vd = np.zeros((n, 6, 12))
    Vd[:, :3, 0:3], Vd[:, :3, 6:9] = I, -I
    Vd[:, 3:, 0:3], Vd[:, 3:, 3:6], Vd[:, 3:, 6:9], Vd[:, 3:, 9:12] = Sl, I, -Sr, -I
    V = np.zeros((n, 12, 6))
    V[:, 0:3, :3], V[:, 3:6, :3], V[:, 3:6, 3:] = I, -Sl, I
    V[:, 6:9, :3], V[:, 9:12, :3], V[:, 9:12, 3:] = -I, Sr, -I
    return 0.5 * Vd, V


class NumpyAdmittance:
    """The controller of both robots over one rollout: reference tables and the state.

    ``ref``: the :class:`ControlReference` of every control period (leading axis n);
    ``sensor_adr`` (2, 3): sensordata addresses of [force, torque, accelerometer] of each pad;
    ``pad_mass`` (2,) kg: the pad skins behind the sensors (:func:`jaxgrasp.sim.period.pad_wrenches`);
    ``q0`` (2, 6) rad: the measured joints at the start (servo reference, zero offsets).
    """

    def __init__(self, gains: AdmittanceGains, robots: Robots, ref: ControlReference,
                 sensor_adr: np.ndarray, pad_mass: np.ndarray, q0: np.ndarray):
        g = {k: np.asarray(getattr(gains, k), dtype=np.float64) for k in (
            "M_t", "M_r", "D_t", "D_r", "K_t", "K_r", "dt", "pose_gain", "ik_on_reference",
            "torque_weight")}
        h = float(g["dt"])
        self.h = h
        self.M_t, self.K_t, self.M_r, self.K_r = g["M_t"], g["K_t"], g["M_r"], g["K_r"]
        self.den_t = g["M_t"] + h * g["D_t"] + h * h * g["K_t"]
        self.den_r = g["M_r"] + h * g["D_r"]
        self.pose_gain = float(g["pose_gain"])
        self.w_ik = float(g["ik_on_reference"])
        self.R_base = np.asarray(robots.R_base, dtype=np.float64)
        self.R_base_T = np.ascontiguousarray(np.swapaxes(self.R_base, -1, -2))
        self.p_base = np.asarray(robots.p_base, dtype=np.float64)
        self.pad_offset = float(robots.pad_offset)

        # -- the plan's tables, every period at once -------------------------------------
        R_d = np.asarray(ref.R_d, dtype=np.float64)
        n = R_d.shape[0]
        self.n = n
        self.R_d, self.p_d = R_d, np.asarray(ref.p_d, dtype=np.float64)
        self.v_d, self.w_d = np.asarray(ref.v_d, dtype=np.float64), np.asarray(ref.w_d, dtype=np.float64)
        Vd, V = internal_tables(np.asarray(ref.r_BE, dtype=np.float64))
        # the sensed wrench arrives as h[j, axis, (force, torque)] (see read_wrench): the
        # columns of V^dagger in that order
        perm = np.array([6 * j + 3 * c + a for j in range(2) for a in range(3) for c in range(2)])
        self.Vd = np.ascontiguousarray(Vd[:, :, perm])
        f_pd = np.asarray(ref.f_pd, dtype=np.float64)
        z_l = np.asarray(ref.z_l, dtype=np.float64)
        self.h_pd = np.concatenate([f_pd[:, None] * z_l, np.zeros((n, 3))], -1)
        # Delta h_{l,r} = V Delta h_p, then [Delta f_j; Delta t_j] in the desired tool frame j
        # (the torque weighted): one (12, 6) matrix per period
        RT = np.swapaxes(R_d, -1, -2)
        B = np.zeros((n, 12, 12))
        for j in range(2):
            B[:, 6 * j:6 * j + 3, 6 * j:6 * j + 3] = RT[:, j]
            B[:, 6 * j + 3:6 * j + 6, 6 * j + 3:6 * j + 6] = g["torque_weight"][:, None] * RT[:, j]
        self.G = np.ascontiguousarray(B @ V)

        # -- the sensors ---------------------------------------------------------------------
        adr = np.asarray(sensor_adr, dtype=np.intp)
        pm = np.asarray(pad_mass, dtype=np.float64)
        ax = np.arange(3)
        # (2, 3, 2): [pad, axis, (force, torque)]; the torque column subtracts 0 * (a - g)
        self.sens_ft = np.stack([adr[:, 0, None] + ax, adr[:, 1, None] + ax], -1)
        self.sens_acc = np.stack([adr[:, 2, None] + ax, adr[:, 2, None] + ax], -1)
        self.acc_mass = np.stack([np.broadcast_to(pm[:, None], (2, 3)), np.zeros((2, 3))], -1)

        # -- DH constants of both arms: row 0 of T_i = c P0 + s Q0, row 1 = c P1 + s Q1 ------
        a, d = np.asarray(UR10E_A), np.asarray(UR10E_D)
        ca, sa = np.asarray(_CA), np.asarray(_SA)
        z, o = np.zeros(6), np.ones(6)
        self.P0 = np.stack([o, z, z, a], -1)
        self.Q0 = np.stack([z, -ca, sa, z], -1)
        self.P1 = np.stack([z, ca, -sa, z], -1)
        self.Q1 = np.stack([o, z, z, a], -1)
        self.A = np.zeros((2, 6, 4, 4))
        self.A[:, :, 2] = np.stack([z, sa, ca, d], -1)
        self.A[:, :, 3, 3] = 1.0
        self.F = np.zeros((2, 7, 4, 4))
        self.F[:, 0] = np.eye(4)
        self.J = np.zeros((2, 6, 6))
        self.U = np.zeros((2, 3, 2))
        self.qe = np.zeros((2, 4))

        # -- the state ([left, right] leading) -------------------------------------------------
        self.S = np.zeros((2, 3, 3))
        """columns dr (m), dr' (m/s), dw (rad/s) of both robots, in their desired tool frames."""
        self.q_cd = np.zeros((2, 4))
        self.q_cd[:, 0] = 1.0
        self.q_ref = np.array(q0, dtype=np.float64).reshape(2, 6)

    # ---------------------------------------------------------------------------------------

    def read_wrench(self, sens: np.ndarray, site_mat: np.ndarray) -> np.ndarray:
        """(2, 3, 2) pad-on-box wrenches in F_0, [pad, axis, (force, torque)], from the
        sensordata and the (2, 9) pad site axes (:func:`jaxgrasp.sim.period.pad_wrenches`)."""
        Y = sens[self.sens_ft] - self.acc_mass * sens[self.sens_acc]
        return site_mat.reshape(2, 3, 3) @ Y

    def link_frames(self, q: np.ndarray) -> np.ndarray:
        """(2, 7, 4, 4) poses of DH frames 0..6 of both arms in their base frames for the
        joints q (2, 6) (kept in a buffer: valid until the next call)."""
        c, s = np.cos(q)[..., None], np.sin(q)[..., None]
        A, F = self.A, self.F
        A[:, :, 0] = c * self.P0 + s * self.Q0
        A[:, :, 1] = c * self.P1 + s * self.Q1
        F[:, 1] = A[:, 0]
        for i in range(1, 6):
            np.matmul(F[:, i], A[:, i], out=F[:, i + 1])
        return F

    def step(self, k: int, sens: np.ndarray, site_mat: np.ndarray,
             q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One period at control instant ``k`` from the sensordata ``sens``, the pad site axes
        ``site_mat`` (2, 9) and the measured joints ``q`` (2, 6): (servo reference q_ref at
        the period start (2, 6), commanded joint velocities (2, 6) rad/s, Delta h_p (6,)).
        The state (and q_ref, advanced by dt q_dot_c) is updated in place."""
        h = self.h
        # internal-wrench error (eq. 9) and its share, in the desired tool frames
        W = self.read_wrench(sens, site_mat)
        dh_p = self.h_pd[k] - self.Vd[k] @ W.reshape(12)
        g = (self.G[k] @ dh_p).reshape(2, 2, 3)
        df, dt_ = g[:, 0], g[:, 1]

        # admittance (eqs. 31-32); S holds the columns dr, dr', dw of both robots
        S = self.S
        dr, dr_dot, dw = S[..., 0], S[..., 1], S[..., 2]
        v1 = (self.M_t * dr_dot + h * (df - self.K_t * dr)) / self.den_t
        x1 = dr + h * v1
        qc = self.q_cd
        eta, eps = qc[:, :1], qc[:, 1:]
        Ke = self.K_r * eps
        k_eps = 2.0 * (eta * Ke + _cross(eps, Ke))
        w1 = (self.M_r * dw + h * (dt_ - k_eps)) / self.den_r
        # q_cd <- quat_exp(h w1) (x) q_cd, normalised
        phi = h * w1
        th2 = (phi * phi).sum(-1)
        qe = self.qe
        if th2[0] >= 1e-16 and th2[1] >= 1e-16:
            th = np.sqrt(th2)
            half = 0.5 * th
            qe[:, 0] = np.cos(half)
            qe[:, 1:] = (np.sin(half) / th)[:, None] * phi
        else:   # the series of quat_exp near phi = 0, per robot
            small = th2 < 1e-16
            th = np.sqrt(np.where(small, 1.0, th2))
            half = 0.5 * th
            qe[:, 0] = np.where(small, 1.0 - th2 / 8.0, np.cos(half))
            qe[:, 1:] = np.where(small, 0.5 - th2 / 48.0, np.sin(half) / th)[:, None] * phi
        q1 = (qe[:, :, None] * qc[:, None, :]).reshape(2, 16) @ _HAMILTON
        q1 /= np.sqrt((q1 * q1).sum(-1))[:, None]
        S[..., 0], S[..., 1], S[..., 2] = x1, v1, w1
        self.q_cd = q1

        # commanded pad pose and twist in F_0
        R_d = self.R_d[k]
        RS = R_d @ S
        off, Rdv, Rdw = RS[..., 0], RS[..., 1], RS[..., 2]
        p_c = self.p_d[k] + off
        Rq = ((q1[:, :, None] * q1[:, None, :]).reshape(2, 16) @ _QUAT_MAT + _QUAT_MAT0).reshape(2, 3, 3)
        R_c = R_d @ Rq
        w_d = self.w_d[k]
        v_c = self.v_d[k] + _cross(w_d, off) + Rdv
        w_c = w_d + Rdw

        # joint velocities (eq. 34) at the servo reference (or the measured joints)
        wi = self.w_ik
        q_ik = self.q_ref if wi == 1.0 else wi * self.q_ref + (1.0 - wi) * np.asarray(q).reshape(2, 6)
        F = self.link_frames(q_ik)
        Tb = self.R_base @ F[:, 6, :3]                          # [R_f | R_base p_6]
        R_f = Tb[..., :3]
        p_f = Tb[..., 3] + self.p_base
        p_tcp = p_f + self.pad_offset * R_f[..., 2]
        gain = self.pose_gain
        v = v_c + gain * (p_c - p_tcp)
        w = w_c + gain * _rotation_log(R_c @ np.swapaxes(R_f, -1, -2))
        U = self.U
        U[..., 0] = v + _cross(w, p_f - p_tcp)
        U[..., 1] = w
        xi = np.swapaxes(self.R_base_T @ U, -1, -2).reshape(2, 6, 1)   # [v_f; w] in the bases
        # geometric Jacobian in the base frames: column i = [z_i x (p_6 - p_i); z_i]
        z, p = F[:, :6, :3, 2], F[:, :6, :3, 3]
        J = self.J
        J[:, :3] = np.swapaxes(_cross(z, F[:, 6, None, :3, 3] - p), -1, -2)
        J[:, 3:] = np.swapaxes(z, -1, -2)
        qd = _solve(J, xi)[..., 0]

        q_ref = self.q_ref
        self.q_ref = q_ref + h * qd
        return q_ref, qd, dh_p

    @property
    def dr(self) -> np.ndarray:
        """(2, 3) m, r_Ec - r_Ed in the desired tool frames."""
        return self.S[..., 0].copy()

    @property
    def dr_dot(self) -> np.ndarray:
        """(2, 3) m/s, its rate."""
        return self.S[..., 1].copy()

    @property
    def dw(self) -> np.ndarray:
        """(2, 3) rad/s, omega_c - omega_d in the desired tool frames."""
        return self.S[..., 2].copy()


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """(2, 3) rotation vectors (rad) of R (2, 3, 3), as :func:`jaxgrasp.sim.admittance.rotation_log`."""
    u = R.reshape(2, 9) @ _LOG
    c = np.minimum(np.maximum(0.5 * (u[:, 0] - 1.0), -1.0), 1.0)
    vee = u[:, 1:]
    s = np.sqrt((vee * vee).sum(-1))
    th = np.arctan2(s, c)
    if s[0] >= 1e-9 and s[1] >= 1e-9:
        return (th / s)[:, None] * vee
    small = s < 1e-9
    return np.where(small, 1.0, th / np.where(small, 1.0, s))[:, None] * vee


__all__ = ["NumpyAdmittance", "internal_tables"]

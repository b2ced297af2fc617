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

import math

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


_CROSS = _bilinear({(0, 1, 2): 1, (0, 2, 1): -1, (1, 2, 0): 1, (1, 0, 2): -1,
                    (2, 0, 1): 1, (2, 1, 0): -1}, 3, 3, 3)
"""a x b = outer(a, b).reshape(9) @ _CROSS."""


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) skew(v), skew(a) @ b = a x b."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def index_view(a: np.ndarray, idx) -> np.ndarray | None:
    """``a[idx]`` as a view of ``a`` where the integer array ``idx`` is an arithmetic
    progression along each of its axes (e.g. the rows of both arms' joints in ``qpos``), else
    None. The view follows ``a`` (an ``MjData`` array read every period without a gather);
    its zero strides, where ``idx`` repeats, make it read-only in effect."""
    idx = np.asarray(idx, dtype=np.intp)
    if idx.size == 0 or a.ndim == 0:
        return None
    i0 = int(idx.flat[0])
    steps = [int(idx[(0,) * d + (1,) + (0,) * (idx.ndim - d - 1)]) - i0 if idx.shape[d] > 1 else 0
             for d in range(idx.ndim)]
    grid = i0 + sum(st * np.arange(n).reshape((-1,) + (1,) * (idx.ndim - d - 1))
                    for d, (st, n) in enumerate(zip(steps, idx.shape)))
    if not np.array_equal(grid, idx) or idx.min() < 0 or idx.max() >= a.shape[0]:
        return None
    return np.lib.stride_tricks.as_strided(
        a[i0:], idx.shape + a.shape[1:], tuple(st * a.strides[0] for st in steps) + a.strides[1:])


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
        self._bound = self._ft_v = self._acc_v = None

        # -- DH constants of both arms: rows 0, 1 of T_i = c P + s Q -------------------------
        a, d = np.asarray(UR10E_A), np.asarray(UR10E_D)
        ca, sa = np.asarray(_CA), np.asarray(_SA)
        z, o = np.zeros(6), np.ones(6)
        P = np.stack([np.stack([o, z, z, a], -1), np.stack([z, ca, -sa, z], -1)], 1)
        Q = np.stack([np.stack([z, -ca, sa, z], -1), np.stack([o, z, z, a], -1)], 1)
        self._PQ = np.stack([P.reshape(6, 8), Q.reshape(6, 8)], 1)      # (6, 2, 8): [c, s] @ it
        self._cs = np.zeros((2, 6, 1, 2))
        self._c, self._s = self._cs[..., 0, 0], self._cs[..., 0, 1]
        self.A = np.zeros((2, 6, 4, 4))
        self.A[:, :, 2] = np.stack([z, sa, ca, d], -1)
        self.A[:, :, 3, 3] = 1.0
        self.F = np.zeros((2, 7, 4, 4))
        self.F[:, 0] = np.eye(4)
        # views of the buffers, made once (a view costs as much as a small operation)
        self._A01 = self.A.reshape(2, 6, 16)[:, :, None, :8]
        self._chain = [(self.F[:, i], self.A[:, i], self.F[:, i + 1]) for i in range(1, 6)]
        self._F1, self._A0 = self.F[:, 1], self.A[:, 0]
        self._F6 = self.F[:, 6, :3]
        self._z, self._p = self.F[:, :6, :3, 2], self.F[:, :6, :3, 3]
        self._p6 = self.F[:, 6, None, :3, 3]
        self.J = np.zeros((2, 6, 6))
        self._JtT, self._JbT = self.J[:, :3].swapaxes(-1, -2), self.J[:, 3:].swapaxes(-1, -2)
        self._dp = np.zeros((2, 6, 3))
        self._outer = np.zeros((2, 6, 3, 3))
        self._outer9 = self._outer.reshape(2, 6, 9)
        self._zx, self._dpx = self._z[..., :, None], self._dp[..., None, :]

        # -- scalars of the period in plain floats: a NumPy call per 3-vector costs more than
        # the arithmetic (benchmarks/rollout_speed.py) ---------------------------------------
        t3 = lambda v: tuple(float(x) for x in np.broadcast_to(v, (3,)))
        self._gains = tuple(t3(v) for v in (self.M_t, self.K_t, self.den_t, self.M_r, self.K_r, self.den_r))
        self._Rd = self.R_d.reshape(n, 2, 9).tolist()
        self._pd, self._vd, self._wd = (x.tolist() for x in (self.p_d, self.v_d, self.w_d))
        self._Rb = self.R_base.reshape(2, 9).tolist()
        self._pb = self.p_base.tolist()

        # -- the state ([left, right]): dr (m), dr' (m/s), dw (rad/s) in the desired tool
        # frames, q_cd, as tuples of floats; q_ref (2, 6) rad ---------------------------------
        self._S = [((0.0,) * 3,) * 3, ((0.0,) * 3,) * 3]
        self._q_cd = [(1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)]
        self.q_ref = np.array(q0, dtype=np.float64).reshape(2, 6)

    # ---------------------------------------------------------------------------------------

    def bind_sensors(self, sens: np.ndarray) -> None:
        """Read the sensors of this sensordata array (the one ``step`` will be given every
        period) through views instead of gathers, where their addresses allow."""
        ft, acc = index_view(sens, self.sens_ft), index_view(sens, self.sens_acc)
        if ft is not None and acc is not None:
            self._bound, self._ft_v, self._acc_v = sens, ft, acc

    def read_wrench(self, sens: np.ndarray, site_mat: np.ndarray) -> np.ndarray:
        """(2, 3, 2) pad-on-box wrenches in F_0, [pad, axis, (force, torque)], from the
        sensordata and the (2, 9) or (2, 3, 3) pad site axes
        (:func:`jaxgrasp.sim.period.pad_wrenches`)."""
        if sens is self._bound:
            Y = self._ft_v - self.acc_mass * self._acc_v
        else:
            Y = sens[self.sens_ft] - self.acc_mass * sens[self.sens_acc]
        return site_mat.reshape(2, 3, 3) @ Y

    def link_frames(self, q: np.ndarray) -> np.ndarray:
        """(2, 7, 4, 4) poses of DH frames 0..6 of both arms in their base frames for the
        joints q (2, 6) (kept in a buffer: valid until the next call)."""
        np.cos(q, out=self._c)
        np.sin(q, out=self._s)
        np.matmul(self._cs, self._PQ, out=self._A01)     # rows 0, 1 of each T_i: c P + s Q
        F = self.F
        self._F1[...] = self._A0
        matmul = np.matmul
        for Fi, Ai, Fo in self._chain:
            matmul(Fi, Ai, out=Fo)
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
        g = (self.G[k] @ dh_p).tolist()
        # admittance (eqs. 31-32) and the commanded pad pose and twist in F_0, per robot
        cmd = []
        for j in (0, 1):
            S1, q1 = _admittance(self._gains, h, self._S[j], self._q_cd[j], g[6 * j:6 * j + 3],
                                 g[6 * j + 3:6 * j + 6])
            self._S[j], self._q_cd[j] = S1, q1
            cmd.append(_commanded(self._Rd[k][j], self._pd[k][j], self._vd[k][j], self._wd[k][j], S1, q1))

        # joint velocities (eq. 34) at the servo reference (or the measured joints)
        wi = self.w_ik
        q_ik = self.q_ref if wi == 1.0 else wi * self.q_ref + (1.0 - wi) * np.asarray(q).reshape(2, 6)
        self.link_frames(q_ik)
        F6 = self._F6.tolist()
        xi = np.array([_twist(self._Rb[j], self._pb[j], self.pad_offset, self.pose_gain, F6[j], *cmd[j])
                       for j in (0, 1)])[..., None]
        # geometric Jacobian in the base frames: column i = [z_i x (p_6 - p_i); z_i]
        np.subtract(self._p6, self._p, out=self._dp)
        np.multiply(self._zx, self._dpx, out=self._outer)
        np.matmul(self._outer9, _CROSS, out=self._JtT)
        np.copyto(self._JbT, self._z)
        qd = _solve(self.J, xi)[..., 0]

        q_ref = self.q_ref
        self.q_ref = q_ref + h * qd
        return q_ref, qd, dh_p

    @property
    def dr(self) -> np.ndarray:
        """(2, 3) m, r_Ec - r_Ed in the desired tool frames."""
        return np.array([S[0] for S in self._S])

    @property
    def dr_dot(self) -> np.ndarray:
        """(2, 3) m/s, its rate."""
        return np.array([S[1] for S in self._S])

    @property
    def dw(self) -> np.ndarray:
        """(2, 3) rad/s, omega_c - omega_d in the desired tool frames."""
        return np.array([S[2] for S in self._S])

    @property
    def q_cd(self) -> np.ndarray:
        """(2, 4) unit quaternions (w, x, y, z) of R_d^T R_c."""
        return np.array(self._q_cd)


# -- the law on one robot's 3-vectors (tuples), 3x3 matrices (row-major 9-tuples) --------------

def _mv(R, x):
    """R x."""
    return (R[0] * x[0] + R[1] * x[1] + R[2] * x[2], R[3] * x[0] + R[4] * x[1] + R[5] * x[2],
            R[6] * x[0] + R[7] * x[1] + R[8] * x[2])


def _mtv(R, x):
    """R^T x."""
    return (R[0] * x[0] + R[3] * x[1] + R[6] * x[2], R[1] * x[0] + R[4] * x[1] + R[7] * x[2],
            R[2] * x[0] + R[5] * x[1] + R[8] * x[2])


def _mm(A, B):
    """A B."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _mmt(A, B):
    """A B^T."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (a0 * b0 + a1 * b1 + a2 * b2, a0 * b3 + a1 * b4 + a2 * b5, a0 * b6 + a1 * b7 + a2 * b8,
            a3 * b0 + a4 * b1 + a5 * b2, a3 * b3 + a4 * b4 + a5 * b5, a3 * b6 + a4 * b7 + a5 * b8,
            a6 * b0 + a7 * b1 + a8 * b2, a6 * b3 + a7 * b4 + a8 * b5, a6 * b6 + a7 * b7 + a8 * b8)


def _vcross(a, b):
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _admittance(gains, h, S, qc, df, dt_):
    """One step of eqs. 31-32 for one robot: ((dr, dr', dw), q_cd) after, from those before
    and the force and torque errors df, dt_ in its desired tool frame."""
    (Mt0, Mt1, Mt2), (Kt0, Kt1, Kt2), (nt0, nt1, nt2), (Mr0, Mr1, Mr2), K_r, (nr0, nr1, nr2) = gains
    (x0, x1, x2), (u0, u1, u2), (o0, o1, o2) = S
    v = ((Mt0 * u0 + h * (df[0] - Kt0 * x0)) / nt0, (Mt1 * u1 + h * (df[1] - Kt1 * x1)) / nt1,
         (Mt2 * u2 + h * (df[2] - Kt2 * x2)) / nt2)
    x = (x0 + h * v[0], x1 + h * v[1], x2 + h * v[2])
    b0, b1, b2, b3 = qc
    k0, k1, k2 = K_r[0] * b1, K_r[1] * b2, K_r[2] * b3
    c0, c1, c2 = b2 * k2 - b3 * k1, b3 * k0 - b1 * k2, b1 * k1 - b2 * k0
    w1 = ((Mr0 * o0 + h * (dt_[0] - 2.0 * (b0 * k0 + c0))) / nr0,
          (Mr1 * o1 + h * (dt_[1] - 2.0 * (b0 * k1 + c1))) / nr1,
          (Mr2 * o2 + h * (dt_[2] - 2.0 * (b0 * k2 + c2))) / nr2)
    # q_cd <- quat_exp(h w1) (x) q_cd, normalised (the series of quat_exp near phi = 0)
    p0, p1, p2 = h * w1[0], h * w1[1], h * w1[2]
    th2 = p0 * p0 + p1 * p1 + p2 * p2
    if th2 >= 1e-16:
        th = math.sqrt(th2)
        a0, f = math.cos(0.5 * th), math.sin(0.5 * th) / th
    else:
        a0, f = 1.0 - th2 / 8.0, 0.5 - th2 / 48.0
    a1, a2, a3 = f * p0, f * p1, f * p2
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    q1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    y = a0 * b2 + a2 * b0 + a3 * b1 - a1 * b3
    z = a0 * b3 + a3 * b0 + a1 * b2 - a2 * b1
    nrm = math.sqrt(w * w + q1 * q1 + y * y + z * z)
    return (x, v, w1), (w / nrm, q1 / nrm, y / nrm, z / nrm)


def _commanded(R_d, p_d, v_d, w_d, S, q):
    """(p_c, R_c, v_c, w_c): the commanded pad pose and twist in F_0 of one robot."""
    off, Rdv, Rdw = _mv(R_d, S[0]), _mv(R_d, S[1]), _mv(R_d, S[2])
    p_c = (p_d[0] + off[0], p_d[1] + off[1], p_d[2] + off[2])
    q0, q1, q2, q3 = q
    Rq = (1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2),
          2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q0 * q1),
          2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    c = _vcross(w_d, off)
    v_c = (v_d[0] + c[0] + Rdv[0], v_d[1] + c[1] + Rdv[1], v_d[2] + c[2] + Rdv[2])
    w_c = (w_d[0] + Rdw[0], w_d[1] + Rdw[1], w_d[2] + Rdw[2])
    return p_c, _mm(R_d, Rq), v_c, w_c


def _twist(Rb, pb, pad_offset, gain, F6, p_c, R_c, v_c, w_c):
    """[v_f; w] (6,) of one flange in its base frame: the commanded pad twist plus the
    closed-loop pose correction, from the flange frame F6 (3 rows [R_6 | p_6]) of the IK joints."""
    R6 = (F6[0][0], F6[0][1], F6[0][2], F6[1][0], F6[1][1], F6[1][2], F6[2][0], F6[2][1], F6[2][2])
    R_f = _mm(Rb, R6)
    t = _mv(Rb, (F6[0][3], F6[1][3], F6[2][3]))
    p_f = (t[0] + pb[0], t[1] + pb[1], t[2] + pb[2])
    p_tcp = (p_f[0] + pad_offset * R_f[2], p_f[1] + pad_offset * R_f[5], p_f[2] + pad_offset * R_f[8])
    lg = _rotation_log3(_mmt(R_c, R_f))
    w = (w_c[0] + gain * lg[0], w_c[1] + gain * lg[1], w_c[2] + gain * lg[2])
    c = _vcross(w, (p_f[0] - p_tcp[0], p_f[1] - p_tcp[1], p_f[2] - p_tcp[2]))
    U = (v_c[0] + gain * (p_c[0] - p_tcp[0]) + c[0], v_c[1] + gain * (p_c[1] - p_tcp[1]) + c[1],
         v_c[2] + gain * (p_c[2] - p_tcp[2]) + c[2])
    return _mtv(Rb, U) + _mtv(Rb, w)


def _rotation_log3(R):
    """(3,) rotation vector (rad) of R (a row-major 9-tuple), as
    :func:`jaxgrasp.sim.admittance.rotation_log`."""
    c = min(max(0.5 * (R[0] + R[4] + R[8] - 1.0), -1.0), 1.0)
    v0, v1, v2 = 0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    f = 1.0 if s < 1e-9 else math.atan2(s, c) / s
    return (f * v0, f * v1, f * v2)


__all__ = ["NumpyAdmittance", "internal_tables"]

"""The control period of :class:`jaxgrasp.sim.admittance_np.NumpyAdmittance` compiled by numba.

Why: a period of the NumPy controller is ~170 NumPy calls on (2, ...) arrays, each costing
about a microsecond, several times the two ``mj_step`` calls of the period; compiled, the
same law on scalars costs a few microseconds (``benchmarks/rollout_speed.py``). The law,
its tables (built by :class:`~jaxgrasp.sim.admittance_np.NumpyAdmittance`) and the order
of its steps are those of :meth:`NumpyAdmittance.step
<jaxgrasp.sim.admittance_np.NumpyAdmittance.step>`, float64 without fast-math;
``tests/test_sim_admittance_np.py`` holds the two equal to rounding. The kernels also do
the loop's per-step glue of the C back end (joint reads, servo inputs, feed-forward,
records), so that a period is a handful of calls from Python.

numba compiles the kernels on their first call in each process (a few seconds; its
on-disk cache is not used: it stores pickles). Without numba the C back end runs the NumPy
controller (:func:`available`).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - the sim extra installs numba
    numba = None


def available() -> bool:
    """Whether numba is importable (the C back end then runs these kernels)."""
    return numba is not None


def _jit(f):
    return numba.njit(error_model="numpy", fastmath=False, nogil=True)(f) if numba is not None else f


@_jit
def _cross_into(out, a0, a1, a2, b0, b1, b2):
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0


@_jit
def _solve6(J, b, x):
    """x = J^-1 b for one 6x6 J (Gaussian elimination with partial pivoting; J, b overwritten)."""
    n = 6
    for c in range(n):
        p = c
        m = abs(J[c, c])
        for r in range(c + 1, n):
            if abs(J[r, c]) > m:
                m, p = abs(J[r, c]), r
        if p != c:
            for j in range(n):
                J[c, j], J[p, j] = J[p, j], J[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = J[r, c] / J[c, c]
            for j in range(c + 1, n):
                J[r, j] -= f * J[c, j]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        s = b[r]
        for j in range(r + 1, n):
            s -= J[r, j] * x[j]
        x[r] = s / J[r, r]


@_jit
def _wrench_error(k, sens, site_xmat, tcp, sens_ft, sens_acc, acc_mass, h_pd, Vd, G, dh_p, g):
    """dh_p (6,) = h_pd - V^dagger W (eq. 9) and g (12,) = its share in the desired tool frames."""
    W = np.empty(12)
    for j in range(2):
        m = site_xmat[tcp[j]]
        for c in range(2):
            y0 = sens[sens_ft[j, 0, c]] - acc_mass[j, 0, c] * sens[sens_acc[j, 0, c]]
            y1 = sens[sens_ft[j, 1, c]] - acc_mass[j, 1, c] * sens[sens_acc[j, 1, c]]
            y2 = sens[sens_ft[j, 2, c]] - acc_mass[j, 2, c] * sens[sens_acc[j, 2, c]]
            for i in range(3):
                W[6 * j + 2 * i + c] = m[3 * i] * y0 + m[3 * i + 1] * y1 + m[3 * i + 2] * y2
    for r in range(6):
        s = 0.0
        for q in range(12):
            s += Vd[k, r, q] * W[q]
        dh_p[r] = h_pd[k, r] - s
    for r in range(12):
        s = 0.0
        for q in range(6):
            s += G[k, r, q] * dh_p[q]
        g[r] = s


@_jit
def _admittance(j, g, gk, h, S, q_cd):
    """Eqs. 31-32 for robot j: S[j] (columns dr, dr', dw) and q_cd[j] advanced in place."""
    Ke = np.empty(3)
    cr = np.empty(3)
    for i in range(3):
        Ke[i] = gk[4, i] * q_cd[j, 1 + i]
    _cross_into(cr, q_cd[j, 1], q_cd[j, 2], q_cd[j, 3], Ke[0], Ke[1], Ke[2])
    eta = q_cd[j, 0]
    phi = np.empty(3)
    th2 = 0.0
    for i in range(3):
        df, dt_ = g[6 * j + i], g[6 * j + 3 + i]
        v1 = (gk[0, i] * S[j, i, 1] + h * (df - gk[1, i] * S[j, i, 0])) / gk[2, i]
        k_eps = 2.0 * (eta * Ke[i] + cr[i])
        w1 = (gk[3, i] * S[j, i, 2] + h * (dt_ - k_eps)) / gk[5, i]
        S[j, i, 0] = S[j, i, 0] + h * v1
        S[j, i, 1] = v1
        S[j, i, 2] = w1
        phi[i] = h * w1
        th2 += phi[i] * phi[i]
    # q_cd <- quat_exp(h w1) (x) q_cd, normalised (the series near phi = 0)
    if th2 < 1e-16:
        a0, f = 1.0 - th2 / 8.0, 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        a0, f = math.cos(0.5 * th), math.sin(0.5 * th) / th
    a1, a2, a3 = f * phi[0], f * phi[1], f * phi[2]
    b0, b1, b2, b3 = q_cd[j, 0], q_cd[j, 1], q_cd[j, 2], q_cd[j, 3]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    x = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    y = a0 * b2 + a2 * b0 + a3 * b1 - a1 * b3
    z = a0 * b3 + a3 * b0 + a1 * b2 - a2 * b1
    nrm = math.sqrt(w * w + x * x + y * y + z * z)
    q_cd[j, 0], q_cd[j, 1], q_cd[j, 2], q_cd[j, 3] = w / nrm, x / nrm, y / nrm, z / nrm


@_jit
def _flange(q, dh, F):
    """DH frames 0..6 of one arm (3x4 rows of each) for the joints q (6,), into F (7, 3, 4)."""
    F[0] = 0.0
    F[0, 0, 0] = F[0, 1, 1] = F[0, 2, 2] = 1.0
    A = np.zeros((3, 4))
    for i in range(6):
        c, s = math.cos(q[i]), math.sin(q[i])
        a, d, ca, sa = dh[0, i], dh[1, i], dh[2, i], dh[3, i]
        A[0, 0], A[0, 1], A[0, 2], A[0, 3] = c, -s * ca, s * sa, a * c
        A[1, 0], A[1, 1], A[1, 2], A[1, 3] = s, c * ca, -c * sa, a * s
        A[2, 0], A[2, 1], A[2, 2], A[2, 3] = 0.0, sa, ca, d
        for r in range(3):
            for col in range(4):
                F[i + 1, r, col] = (F[i, r, 0] * A[0, col] + F[i, r, 1] * A[1, col]
                                    + F[i, r, 2] * A[2, col])
            F[i + 1, r, 3] += F[i, r, 3]


@_jit
def _rotation_log_into(R, out):
    """out (3,) = the rotation vector (rad) of R (3, 3), as ``rotation_log``."""
    c = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    v0, v1, v2 = 0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]), 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    f = 1.0 if s < 1e-9 else math.atan2(s, c) / s
    out[0], out[1], out[2] = f * v0, f * v1, f * v2


@_jit
def _commanded(j, k, S, q_cd, R_d, p_d, v_d, w_d, p_c, R_c, v_c, w_c):
    """Commanded pad pose and twist of robot j in F_0 from the admittance state."""
    off, dv = np.empty(3), np.empty(3)
    for i in range(3):
        o = v = w = 0.0
        for a in range(3):
            o += R_d[k, j, i, a] * S[j, a, 0]
            v += R_d[k, j, i, a] * S[j, a, 1]
            w += R_d[k, j, i, a] * S[j, a, 2]
        off[i], dv[i] = o, v
        p_c[i] = p_d[k, j, i] + o
        w_c[i] = w_d[k, j, i] + w
    cr = np.empty(3)
    _cross_into(cr, w_d[k, j, 0], w_d[k, j, 1], w_d[k, j, 2], off[0], off[1], off[2])
    for i in range(3):
        v_c[i] = v_d[k, j, i] + cr[i] + dv[i]
    q0, q1, q2, q3 = q_cd[j, 0], q_cd[j, 1], q_cd[j, 2], q_cd[j, 3]
    Rq = np.empty((3, 3))
    Rq[0, 0], Rq[0, 1], Rq[0, 2] = 1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2)
    Rq[1, 0], Rq[1, 1], Rq[1, 2] = 2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q0 * q1)
    Rq[2, 0], Rq[2, 1], Rq[2, 2] = 2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    for r in range(3):
        for c in range(3):
            R_c[r, c] = R_d[k, j, r, 0] * Rq[0, c] + R_d[k, j, r, 1] * Rq[1, c] + R_d[k, j, r, 2] * Rq[2, c]


@_jit
def _joint_rates(q_ik, dh, R_base, p_base, pad_offset, gain, p_c, R_c, v_c, w_c, qd):
    """Joint velocities (eq. 34) of one arm at the joints q_ik: the commanded pad twist plus
    the closed-loop pose correction, through its geometric Jacobian in the base frame."""
    F = np.empty((7, 3, 4))
    _flange(q_ik, dh, F)
    R_f, p_f, p_tcp = np.empty((3, 3)), np.empty(3), np.empty(3)
    for r in range(3):
        pf = 0.0
        for c in range(3):
            R_f[r, c] = R_base[r, 0] * F[6, 0, c] + R_base[r, 1] * F[6, 1, c] + R_base[r, 2] * F[6, 2, c]
            pf += R_base[r, c] * F[6, c, 3]
        p_f[r] = pf + p_base[r]
    for r in range(3):
        p_tcp[r] = p_f[r] + pad_offset * R_f[r, 2]
    E = np.empty((3, 3))       # R_c R_f^T
    for r in range(3):
        for c in range(3):
            E[r, c] = R_c[r, 0] * R_f[c, 0] + R_c[r, 1] * R_f[c, 1] + R_c[r, 2] * R_f[c, 2]
    lg, w, cr = np.empty(3), np.empty(3), np.empty(3)
    _rotation_log_into(E, lg)
    for i in range(3):
        w[i] = w_c[i] + gain * lg[i]
    _cross_into(cr, w[0], w[1], w[2], p_f[0] - p_tcp[0], p_f[1] - p_tcp[1], p_f[2] - p_tcp[2])
    xi = np.empty(6)
    for i in range(3):     # [v_f; w] in the base frame
        u0 = u1 = 0.0
        for a in range(3):
            u0 += R_base[a, i] * (v_c[a] + gain * (p_c[a] - p_tcp[a]) + cr[a])
            u1 += R_base[a, i] * w[a]
        xi[i], xi[3 + i] = u0, u1
    J = np.empty((6, 6))     # column i = [z_i x (p_6 - p_i); z_i]
    for i in range(6):
        z0, z1, z2 = F[i, 0, 2], F[i, 1, 2], F[i, 2, 2]
        _cross_into(cr, z0, z1, z2, F[6, 0, 3] - F[i, 0, 3], F[6, 1, 3] - F[i, 1, 3], F[6, 2, 3] - F[i, 2, 3])
        J[0, i], J[1, i], J[2, i], J[3, i], J[4, i], J[5, i] = cr[0], cr[1], cr[2], z0, z1, z2
    _solve6(J, xi, qd)


@_jit
def control(k, qpos, qa, sens, site_xmat, tcp, sens_ft, sens_acc, acc_mass, h_pd, Vd, G,
            R_d, p_d, v_d, w_d, gk, sc, dh, R_base, p_base, S, q_cd, q_ref, u0,
            r_q, r_qd, r_dh_p):
    """One period at control instant k: reads the joints (qpos at qa) and the sensors of the
    last forward pass, records q, q_dot_c and Delta h_p in row k of r_q, r_qd, r_dh_p,
    writes the servo reference at the period start into u0 (2, 6) and advances the state
    (S, q_cd, q_ref) in place. ``sc`` = [dt, pose_gain, ik_on_reference, pad_offset];
    ``gk`` (6, 3) = [M_t, K_t, M_t + h D_t + h^2 K_t, M_r, K_r, M_r + h D_r];
    ``dh`` (4, 6) = the DH a, d, cos alpha, sin alpha."""
    h, gain, wi, pad_offset = sc[0], sc[1], sc[2], sc[3]
    for j in range(2):
        for i in range(6):
            r_q[k, j, i] = qpos[qa[6 * j + i]]
    g = np.empty(12)
    _wrench_error(k, sens, site_xmat, tcp, sens_ft, sens_acc, acc_mass, h_pd, Vd, G, r_dh_p[k], g)
    p_c, v_c, w_c, R_c, q_ik = np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)), np.empty(6)
    for j in range(2):
        _admittance(j, g, gk, h, S, q_cd)
        _commanded(j, k, S, q_cd, R_d, p_d, v_d, w_d, p_c, R_c, v_c, w_c)
        for i in range(6):
            q_ik[i] = q_ref[j, i] if wi == 1.0 else wi * q_ref[j, i] + (1.0 - wi) * r_q[k, j, i]
        _joint_rates(q_ik, dh, R_base[j], p_base[j], pad_offset, gain, p_c, R_c, v_c, w_c, r_qd[k, j])
        for i in range(6):
            u0[j, i] = q_ref[j, i]
            q_ref[j, i] = q_ref[j, i] + h * r_qd[k, j, i]


@_jit
def servo(k, coef, u0, r_qd, act, ctrl, feedforward, da, tau, qfrc_bias, qfrc_passive, qfrc_applied):
    """The servo inputs of one sub-step, ctrl[act] = u0 + coef q_dot_c, and with
    ``feedforward`` the arm torques qfrc_applied = (M q_ddot_d + bias - passive) on the arm
    dofs ``da`` (tau = M q_ddot_d from ``mj_mulM``), zero elsewhere."""
    for j in range(2):
        for i in range(6):
            ctrl[act[6 * j + i]] = u0[j, i] + coef[j, i] * r_qd[k, j, i]
    if feedforward:
        qfrc_applied[:] = 0.0
        for i in range(da.shape[0]):
            qfrc_applied[da[i]] = tau[da[i]] + qfrc_bias[da[i]] - qfrc_passive[da[i]]


@_jit
def record(k, b, tcp, xpos, xquat, sens, site_xpos, site_xmat, r_box_pos, r_box_quat, sens_hist,
           r_pad_pos, r_pad_mat):
    """Row k of the poses and raw sensors after a forward pass."""
    r_box_pos[k] = xpos[b]
    r_box_quat[k] = xquat[b]
    sens_hist[k] = sens
    for j in range(2):
        r_pad_pos[k, j] = site_xpos[tcp[j]]
        for i in range(9):
            r_pad_mat[k, j, i // 3, i % 3] = site_xmat[tcp[j], i]


__all__ = ["available", "control", "servo", "record"]

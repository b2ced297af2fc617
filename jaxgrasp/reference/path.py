"""The path and the object's motion in CasADi: clamped B-spline (eq. 18), XYZ Euler angles
and their rates (eqs. 19-22).

The spline is the Cox-de Boor recursion turned into per-span polynomials; omega_dot comes
from CasADi's own derivative of A(theta) theta_dot, not a hand-written A_dot.
"""

from __future__ import annotations

import math

import numpy as np

from jaxgrasp.runtime.extras import require

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")


def clamped_knots_np(n_ctrl: int, degree: int) -> np.ndarray:
    """Knots [0]*(d+1) + uniform interior (n-d-1 knots in (0, 1)) + [1]*(d+1)."""
    inner = np.arange(1, n_ctrl - degree) / (n_ctrl - degree)
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def bspline_basis_expr(s, n_ctrl: int, degree: int) -> list:
    """The n B-spline basis functions B_j^d(s) as CasADi expressions (Cox-de Boor).

    The first and last non-empty knot spans are extended to -inf and +inf, so outside
    [0, 1] the spline continues as the polynomial of its end span (keeps RK4 sub-steps that
    overshoot s = 1 finite and smooth).
    """
    t = clamped_knots_np(n_ctrl, degree)
    m = len(t) - 1
    spans = [i for i in range(m) if t[i + 1] > t[i]]
    first, last = spans[0], spans[-1]
    B = []
    for i in range(m):
        if t[i + 1] <= t[i]:
            B.append(0)
            continue
        lo = (s >= t[i]) if i != first else 1
        hi = (s < t[i + 1]) if i != last else 1
        B.append(lo * hi)
    for k in range(1, degree + 1):
        nxt = []
        for i in range(m - k):
            term = 0
            if t[i + k] > t[i]:
                term = term + (s - t[i]) / (t[i + k] - t[i]) * B[i]
            if t[i + k + 1] > t[i + 1]:
                term = term + (t[i + k + 1] - s) / (t[i + k + 1] - t[i + 1]) * B[i + 1]
            nxt.append(term)
        B = nxt
    assert len(B) == n_ctrl
    return B


def span_polynomials(n_ctrl: int, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-span Taylor coefficients of the basis: (starts (S,), C (S, d+1, n)).

    On span k, B_j(s) = sum_i C[k, i, j] (s - starts[k])^i. The coefficients are the
    derivatives at the span start of the Cox-de Boor polynomials of that span
    (:func:`bspline_basis_expr` with only that span's indicator on), divided by i!.
    """
    t = clamped_knots_np(n_ctrl, degree)
    spans = [i for i in range(len(t) - 1) if t[i + 1] > t[i]]
    s = ca.SX.sym("s")
    B = ca.vertcat(*bspline_basis_expr(s, n_ctrl, degree))
    ders = [B]
    for _ in range(degree):
        ders.append(ca.jacobian(ders[-1], s))
    fder = ca.Function("bder", [s], ders)
    C = np.zeros((len(spans), degree + 1, n_ctrl))
    for k, i in enumerate(spans):
        mid = 0.5 * (t[i] + t[i + 1])   # evaluate inside the span; Taylor-shift to t[i]
        vals = [np.asarray(v).ravel() for v in fder(mid)]
        # Taylor coefficients at mid, then re-expanded at the span start t[i]
        cm = np.array([vals[m] / math.factorial(m) for m in range(degree + 1)])
        dlt = t[i] - mid
        for a in range(degree + 1):
            C[k, a] = sum(math.comb(m, a) * cm[m] * dlt ** (m - a) for m in range(a, degree + 1))
    return t[spans], C


def path_function(position: np.ndarray, euler_xyz: np.ndarray, degree: int) -> ca.Function:
    """ca.Function ``path``: s -> (r, r', r'', theta, theta', theta''), each (3,), F_0.

    r in m, theta in rad; primes are d/ds (eqs. 18-20). Evaluated as the piecewise
    polynomial of :func:`span_polynomials` (the span's coefficients picked by indicator
    sums, then Horner in s - start), whose s-derivatives are much cheaper to differentiate
    again than the Cox-de Boor recursion; the end spans extend beyond [0, 1].
    """
    position = np.asarray(position, dtype=float)
    euler_xyz = np.asarray(euler_xyz, dtype=float)
    n = position.shape[0]
    starts, C = span_polynomials(n, degree)
    ctrl = np.concatenate([position, euler_xyz], 1)            # (n, 6)
    A = np.einsum("kij,jd->kid", C, ctrl)                       # (S, d+1, 6)
    s = ca.SX.sym("s")
    S = len(starts)
    ind = []
    for k in range(S):
        lo = (s >= starts[k]) if k > 0 else 1
        hi = (s < starts[k + 1]) if k < S - 1 else 1
        ind.append(lo * hi)
    ind = ca.vertcat(*ind)
    t0 = ca.dot(ind, ca.DM(starts)) if S > 1 else float(starts[0])
    tau = s - t0
    coef = [ca.mtimes(ca.DM(A[:, i, :]).T, ind) for i in range(degree + 1)]  # (6,) each
    val = coef[degree]
    for i in range(degree - 1, -1, -1):
        val = coef[i] + tau * val
    d1 = ca.jacobian(val, s)
    d2 = ca.jacobian(d1, s)
    return ca.Function("path", [s], [val[:3], d1[:3], d2[:3], val[3:], d1[3:], d2[3:]], ["s"],
                       ["r", "dr", "ddr", "theta", "dtheta", "ddtheta"])


def _rx(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def _ry(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def _rz(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rotation_xyz_expr(th):
    """R = Rx(theta_x) Ry(theta_y) Rz(theta_z), F_b -> F_0."""
    return ca.mtimes([_rx(th[0]), _ry(th[1]), _rz(th[2])])


def euler_rate_expr(th):
    """A(theta) of eq. (22): omega = A theta_dot in F_0."""
    cx, sx, cy, sy = ca.cos(th[0]), ca.sin(th[0]), ca.cos(th[1]), ca.sin(th[1])
    return ca.vertcat(ca.horzcat(1, 0, sy), ca.horzcat(0, cx, -sx * cy), ca.horzcat(0, sx, cx * cy))


def motion_function(path: ca.Function) -> ca.Function:
    """ca.Function ``motion``: (s, s_dot, s_ddot) -> (r, r_dot, r_ddot, R, omega, omega_dot).

    r_dot = r' s_dot, r_ddot = r'' s_dot^2 + r' s_ddot (eq. 19), theta likewise (eq. 20),
    omega = A theta_dot, omega_dot = A theta_ddot + (d(A theta_dot)/d theta) theta_dot (eq. 21;
    the A_dot term is CasADi's derivative, not a hand-written formula). All in F_0.
    """
    s, sd, sdd = ca.SX.sym("s"), ca.SX.sym("s_dot"), ca.SX.sym("s_ddot")
    r, dr, ddr, th, dth, ddth = path(s)
    thd = dth * sd
    thdd = ddth * sd**2 + dth * sdd
    # omega_dot: A theta_ddot + sum_i dA/dtheta_i theta_dot_i theta_dot
    th_s, v_s = ca.SX.sym("th", 3), ca.SX.sym("v", 3)
    w_of = ca.mtimes(euler_rate_expr(th_s), v_s)
    dwdth = ca.Function("dwdth", [th_s, v_s], [ca.jacobian(w_of, th_s)])
    A = euler_rate_expr(th)
    omega = ca.mtimes(A, thd)
    omega_dot = ca.mtimes(A, thdd) + ca.mtimes(dwdth(th, thd), thd)
    return ca.Function(
        "motion", [s, sd, sdd],
        [r, dr * sd, ddr * sd**2 + dr * sdd, rotation_xyz_expr(th), omega, omega_dot],
        ["s", "s_dot", "s_ddot"], ["r", "r_dot", "r_ddot", "R", "omega", "omega_dot"],
    )

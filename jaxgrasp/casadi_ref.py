"""Independent CasADi + IPOPT reference of the time-optimal control problem (eqs. 17-30).

Everything here is written again with CasADi operations and shares no code with the JAX
model: the clamped B-spline (eq. 18: Cox-de Boor recursion, turned into per-span
polynomials for evaluation), the XYZ Euler kinematics (eqs. 19-22, with omega_dot from
CasADi's own derivative of A(theta) theta_dot, not a hand-written A_dot), the pad wrenches
(eq. 10 in docs/model.md's form), the no-slip rows (eqs. 12, 15), the UR10e standard-DH forward
kinematics, geometric Jacobian and closed-form inverse kinematics. Only the numbers of a
:class:`~jaxgrasp.scenario.Scenario` and the constant matrices of :mod:`jaxgrasp.frames`
are read (as numpy arrays). ``tests/test_casadi_ref.py`` compares it with the JAX model.

Before any NLP, :func:`solve_casadi` runs the static certificate of
:mod:`jaxgrasp.certificate` (evaluated with the JAX model; ``tests/test_certificate.py``
checks it against this module's rows): a box that cannot be held at rest at an end of the
path within fp_max is ``infeasible`` at once, with the reason. IPOPT runs within the
iteration and time limits of :class:`jaxgrasp.limits.SolveLimits`.

Public API: :func:`build_casadi_ocp` (build once), :func:`solve_casadi` (solve, reusing a
build) -> :class:`CasadiSolution`, :func:`casadi_model_functions` (numeric model
functions for cross-checks), :func:`initial_guess`, :func:`benchmark`
(``python -m jaxgrasp.casadi_ref --out table.json``).

The OCP (docs/model.md, "The optimal control problem")
-------------------------------------------------
Multiple shooting on N intervals of length h = t_e / N with piecewise-constant control
u = [s''', f_p'''] and ``substeps`` = M RK4 steps per interval. The (s, f_p) part is a
triple integrator, for which RK4 with constant u is exact. **Full** formulation: the joint
angles q_l, q_r are states with q_j' = J_j(q_j)^-1 xi_j(s, s_dot), integrated by the same
RK4 steps (stage slopes and sub-step states lifted, see :func:`build_casadi_ocp`); the
joint-speed bounds act on J(q)^-1 xi at the state q. **Reduced** formulation: q_j(s) is the
closed-form IK of the followed branch written in CasADi symbols and
q_dot_j = (d q_j / d s) s_dot, the derivative taken by CasADi (a route independent of
J^-1 xi; the two agree to 1e-9, see the tests).

Decision variables: t_e, the states X (at the nodes k = 0..N; full with M > 1 also at the
sub-step points), the controls U_k (k = 0..N-1), and for the **const** variant one
constant f_p (then the state is [s, s_dot, s_ddot] and u = [s''']: the f_p jerk, rate and
acceleration are identically zero, so the redundant end conditions on them are not
imposed). The running cost 1 + k1 f_p + k2 u'u is integrated exactly (f_p is a cubic in t).

Constraints at every node k = 0..N and, for M > 1, at the M-1 interior RK4 points of every
interval ("dense" mode): the eight no-slip rows (N, <= 0), |q_dot_ji| <= qdot_max_i for
the 12 joints, fp_min <= f_p <= fp_max (vary: node values as variable bounds, interior
values as constraints); |u_i| <= jerk_max_i; s(0) = 0, s(t_e) = 1, s_dot = s_ddot = 0 at both
ends, for vary also f_p_dot = f_p_ddot = 0 at both ends; for full q(0) = IK(s = 0), q(t_e)
free; 0 <= s <= 1 at the state points (keeps the path in its domain; inactive at the
optimum) and 0.05 s <= t_e <= 500 s.

Numeric parameters. One built NLP is re-solved for new values of mass, size, com_offset,
mu, safety, pad_radius, pad_offset, k1, k2 (NLP parameters p, :data:`PARAM_NAMES`) and
fp_min, fp_max, jerk_max, qdot_max (bounds), so a loop over mu reuses one solver. Frozen
into the build: the path control points, degree, base placements, IK seeds and the IK
branch and angle-unwrapping centres chosen from them.

IK branch. At s = 0 the closed-form branch (of 8) nearest to each seed (after adding
multiples of 2 pi per joint) is chosen and followed along the whole path; each angle is
re-centred, c + atan2(sin(q - c), cos(q - c)), on the middle c of its unwrapped range over
the path, so the symbolic q(s) is continuous with no 2 pi jumps. Without seeds, the
branch maximising the smallest sigma_min(J) over the path is taken.

Initial guess (deterministic, no per-scenario tuning): s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5,
tau = t / t_e (rest to rest); f_p constant at f_0 = clip(1.25 max_s f_static(s), fp_min,
fp_max), f_static(s) the smallest f_p meeting the no-slip rows at rest at s (each row is
affine in f_p with slope -1); t_e the smallest value meeting the jerk bound
(60 / t_e^3 <= jerk_max_s) and the joint-speed bound (|q'(s)| s_dot <= qdot_max on 401
samples), times 1.1, then multiplied by 1.1 until the no-slip rows hold at 401 samples for
f_0 (at most 60 times; not at all when they fail even at rest: the scenario is then
infeasible and a slow guess only worsens IPOPT's conditioning); u from the polynomial's
jerk at the interval midpoints (clipped to the bound), q and the RK4 slopes from the IK.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from jaxgrasp import frames as _frames
from jaxgrasp.certificate import StaticCertificate, static_certificate
from jaxgrasp.extras import require
from jaxgrasp.limits import DEFAULT_LIMITS, IPOPT_STATUS, SolveLimits
from jaxgrasp.scenario import GRAVITY

ca = require("casadi", "reference", "jaxgrasp.casadi_ref (the IPOPT reference)")

# ---------------------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------------------

UR10E_A = np.array([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0])
"""m, standard-DH link lengths a_i of the UR10e."""
UR10E_D = np.array([0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655])
"""m, standard-DH offsets d_i."""
UR10E_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
"""rad, standard-DH twists alpha_i."""

R_BL = np.asarray(_frames.R_BL, dtype=float)
"""(3, 3) F_l axes in F_b (read from jaxgrasp.frames as numbers)."""
R_L_TOOL = (np.asarray(_frames.R_L_TOOL_LEFT, dtype=float),
            np.asarray(_frames.R_L_TOOL_RIGHT, dtype=float))
"""Left and right tool (flange) axes in F_l."""

PARAM_NAMES: tuple[str, ...] = (
    "mass", "size_a", "size_b", "size_c", "e_x", "e_y", "mu", "safety", "pad_radius",
    "pad_offset", "k1", "k2",
)
"""Entries of the NLP parameter vector p, in order."""

NO_SLIP_ROWS: tuple[str, ...] = (
    "normal_left", "normal_right", "cone_left", "cone_right", "torsion_left_pos",
    "torsion_left_neg", "torsion_right_pos", "torsion_right_neg",
)
"""The eight no-slip rows (N, <= 0), in the order of :func:`no_slip_expr`."""

VARIANTS = ("const", "vary")
FORMULATIONS = ("reduced", "full")

IPOPT_TOL = 1e-8
"""IPOPT's default convergence tolerance here (the JAX solver's KKT tolerances are as tight)."""


def ipopt_options(limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL, print_level: int = 0) -> dict:
    """The IPOPT options of every solve (MUMPS, tolerance, limits); plans record them."""
    return {"ipopt.linear_solver": "mumps", "ipopt.print_level": int(print_level),
            "ipopt.tol": float(tol), "ipopt.sb": "yes", "print_time": False, **limits.ipopt_options()}


# IPOPT return statuses -> CasadiSolution.status (limits.py: the limits and their labels)
_STATUS = IPOPT_STATUS


# ---------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------


def scenario_params(scn) -> np.ndarray:
    """(12,) numeric NLP parameter vector p of :data:`PARAM_NAMES` from a Scenario."""
    size = np.asarray(scn.size, dtype=float)
    com = np.asarray(scn.com_offset, dtype=float)
    f = lambda x: float(np.asarray(x))  # noqa: E731
    return np.array([
        f(scn.mass), size[0], size[1], size[2], com[0], com[1], f(scn.mu), f(scn.safety),
        f(scn.pad_radius), f(scn.pad_offset), f(scn.k1), f(scn.k2),
    ])


def _unpack(p) -> dict[str, Any]:
    """Dict of named scalar expressions from a (12,) parameter vector (SX or DM)."""
    return {name: p[i] for i, name in enumerate(PARAM_NAMES)}


# ---------------------------------------------------------------------------------------
# B-spline path (eq. 18)
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Rotations and object motion (eqs. 19-22)
# ---------------------------------------------------------------------------------------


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


def _rpy_np(rpy) -> np.ndarray:
    """URDF R = Rz(yaw) Ry(pitch) Rx(roll) as a numpy array."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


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


# ---------------------------------------------------------------------------------------
# Wrenches (eq. 10) and no-slip rows (eqs. 12, 15)
# ---------------------------------------------------------------------------------------


def contact_offsets_expr(prm) -> tuple:
    """{r_BE_l}_l = [e_x, e_y, -a/2], {r_BE_r}_l = [e_x, e_y, +a/2] (eq. 16)."""
    half = 0.5 * prm["size_a"]
    return (ca.vertcat(prm["e_x"], prm["e_y"], -half), ca.vertcat(prm["e_x"], prm["e_y"], half))


def wrenches_expr(R, r_ddot, omega, omega_dot, f_p, prm) -> dict:
    """Pad wrenches in F_0 and projected on F_l (docs/model.md "Wrenches", eq. 10, t_p = 0).

    f_b = m (r_ddot - g), t_b = Theta omega_dot + omega x Theta omega, Theta = R Theta_b R',
    f_l = f_b/2 + f_p z_l, f_r = f_b/2 - f_p z_l, t_l = t_b/2 - r_BEl x f_l,
    t_r = t_b/2 - r_BEr x f_r. Keys f_l, f_r, t_l, t_r (F_0), *_local (F_l), f_b, t_b.
    """
    m, a, b, c = prm["mass"], prm["size_a"], prm["size_b"], prm["size_c"]
    theta_b = ca.diag(ca.vertcat(b**2 + c**2, a**2 + c**2, a**2 + b**2)) * (m / 12.0)
    Theta = ca.mtimes([R, theta_b, R.T])
    g = ca.DM([0.0, 0.0, -GRAVITY])
    f_b = m * (r_ddot - g)
    t_b = ca.mtimes(Theta, omega_dot) + ca.cross(omega, ca.mtimes(Theta, omega))
    R0l = ca.mtimes(R, ca.DM(R_BL))
    z_l = R0l[:, 2]
    rl_l, rr_l = contact_offsets_expr(prm)
    r_l, r_r = ca.mtimes(R0l, rl_l), ca.mtimes(R0l, rr_l)
    f_l = 0.5 * f_b + f_p * z_l
    f_r = 0.5 * f_b - f_p * z_l
    t_l = 0.5 * t_b - ca.cross(r_l, f_l)
    t_r = 0.5 * t_b - ca.cross(r_r, f_r)
    loc = lambda v: ca.mtimes(R0l.T, v)  # noqa: E731
    return dict(f_b=f_b, t_b=t_b, f_l=f_l, f_r=f_r, t_l=t_l, t_r=t_r, r_BEl=r_l, r_BEr=r_r,
                f_l_local=loc(f_l), f_r_local=loc(f_r), t_l_local=loc(t_l), t_r_local=loc(t_r))


def no_slip_expr(w: dict, prm, eps: float):
    """(8,) no-slip rows of :data:`NO_SLIP_ROWS`, N, each <= 0 when the grasp holds.

    mu* = safety mu, c = 2/3 mu* R, f_T = sqrt(f_Tx^2 + f_Ty^2 + eps^2).
    """
    mu_s = prm["safety"] * prm["mu"]
    cc = (2.0 / 3.0) * mu_s * prm["pad_radius"]
    fl, fr = w["f_l_local"], w["f_r_local"]
    tlN, trN = w["t_l_local"][2], w["t_r_local"][2]
    flT = ca.sqrt(fl[0] ** 2 + fl[1] ** 2 + eps**2)
    frT = ca.sqrt(fr[0] ** 2 + fr[1] ** 2 + eps**2)
    return ca.vertcat(
        -fl[2], fr[2], flT / mu_s - fl[2], frT / mu_s + fr[2],
        tlN / cc - fl[2], -tlN / cc - fl[2], trN / cc + fr[2], -trN / cc + fr[2],
    )


# ---------------------------------------------------------------------------------------
# UR10e kinematics: standard DH FK, geometric Jacobian, closed-form IK
# ---------------------------------------------------------------------------------------


def _dh(q, a: float, d: float, alpha: float):
    """T = Rz(q) Tz(d) Tx(a) Rx(alpha) (standard DH)."""
    c, s = ca.cos(q), ca.sin(q)
    ca_, sa = float(np.cos(alpha)), float(np.sin(alpha))
    return ca.vertcat(
        ca.horzcat(c, -s * ca_, s * sa, a * c),
        ca.horzcat(s, c * ca_, -c * sa, a * s),
        ca.horzcat(0, sa, ca_, d),
        ca.horzcat(0, 0, 0, 1),
    )


def _inv_T(T):
    R, p = T[:3, :3], T[:3, 3]
    return ca.vertcat(ca.horzcat(R.T, -ca.mtimes(R.T, p)), ca.horzcat(0, 0, 0, 1))


def fk_expr(q):
    """Flange pose T_06(q) (4x4) in the robot base frame."""
    T = _dh(q[0], UR10E_A[0], UR10E_D[0], UR10E_ALPHA[0])
    for i in range(1, 6):
        T = ca.mtimes(T, _dh(q[i], UR10E_A[i], UR10E_D[i], UR10E_ALPHA[i]))
    return T


def jacobian_expr(q):
    """Geometric Jacobian (6x6) in the base frame: [v of the flange origin; omega]."""
    T = None
    zs, os_ = [], []
    for i in range(6):
        if T is None:
            zs.append(ca.DM([0.0, 0.0, 1.0]))
            os_.append(ca.DM([0.0, 0.0, 0.0]))
            T = _dh(q[0], UR10E_A[0], UR10E_D[0], UR10E_ALPHA[0])
        else:
            zs.append(T[:3, 2])
            os_.append(T[:3, 3])
            T = ca.mtimes(T, _dh(q[i], UR10E_A[i], UR10E_D[i], UR10E_ALPHA[i]))
    p6 = T[:3, 3]
    cols = [ca.vertcat(ca.cross(zs[i], p6 - os_[i]), zs[i]) for i in range(6)]
    return ca.horzcat(*cols)


BRANCH_SIGNS = tuple((s1, s5, s3) for s1 in (1, -1) for s5 in (1, -1) for s3 in (1, -1))
"""Branch b of :func:`ik_expr` uses signs (shoulder, wrist, elbow) = BRANCH_SIGNS[b]."""


def ik_expr(T, branch: int):
    """Closed-form UR IK of one branch (0..7): (6,) angles with T_06(q) = T.

    theta_1 = psi + s1 phi + pi/2, theta_5 = s5 acos(.), theta_6 from the flange axes,
    theta_3 = s3 acos(.) of the planar 2-link (joints 2-3 in frame 1), theta_2, theta_4 by
    atan2. Angles in (-pi, pi] up to the pi/2 shift of theta_1; NaN where unreachable.
    """
    s1, s5, s3 = BRANCH_SIGNS[branch]
    a2, a3 = UR10E_A[1], UR10E_A[2]
    d4, d6 = UR10E_D[3], UR10E_D[5]
    p = T[:3, 3]
    Rm = T[:3, :3]
    p05 = p - d6 * Rm[:, 2]
    psi = ca.atan2(p05[1], p05[0])
    phi = ca.acos(d4 / ca.sqrt(p05[0] ** 2 + p05[1] ** 2))
    t1 = psi + s1 * phi + np.pi / 2
    c1, sn1 = ca.cos(t1), ca.sin(t1)
    t5 = s5 * ca.acos((p[0] * sn1 - p[1] * c1 - d4) / d6)
    t6 = ca.atan2(s5 * (-Rm[0, 1] * sn1 + Rm[1, 1] * c1), s5 * (Rm[0, 0] * sn1 - Rm[1, 0] * c1))
    T14 = ca.mtimes([
        _inv_T(_dh(t1, UR10E_A[0], UR10E_D[0], UR10E_ALPHA[0])), T,
        _inv_T(_dh(t6, UR10E_A[5], UR10E_D[5], UR10E_ALPHA[5])),
        _inv_T(_dh(t5, UR10E_A[4], UR10E_D[4], UR10E_ALPHA[4])),
    ])
    px, py = T14[0, 3], T14[1, 3]
    t3 = s3 * ca.acos((px**2 + py**2 - a2**2 - a3**2) / (2 * a2 * a3))
    t2 = ca.atan2(py, px) - ca.atan2(a3 * ca.sin(t3), a2 + a3 * ca.cos(t3))
    T34 = ca.mtimes(_inv_T(ca.mtimes(_dh(t2, UR10E_A[1], UR10E_D[1], UR10E_ALPHA[1]),
                                     _dh(t3, UR10E_A[2], UR10E_D[2], UR10E_ALPHA[2]))), T14)
    t4 = ca.atan2(T34[1, 0], T34[0, 0])
    return ca.vertcat(t1, t2, t3, t4, t5, t6)


def _wrap_to(q, centre):
    """centre + atan2(sin(q - centre), cos(q - centre)): q moved into (centre - pi, centre + pi]."""
    return centre + ca.atan2(ca.sin(q - centre), ca.cos(q - centre))


# ---------------------------------------------------------------------------------------
# Flange poses and twists (docs/model.md "Tool frames", "Joint velocities")
# ---------------------------------------------------------------------------------------


def _base_np(scn, side: int) -> tuple[np.ndarray, np.ndarray]:
    xyz = scn.left_base_xyz if side == 0 else scn.right_base_xyz
    rpy = scn.left_base_rpy if side == 0 else scn.right_base_rpy
    return _rpy_np(np.asarray(rpy, dtype=float)), np.asarray(xyz, dtype=float)


def flange_world_expr(R, r, side: int, prm) -> tuple:
    """(R_0f, p_f): flange axes and origin in F_0; p_f = E_j - pad_offset z_tool."""
    R0l = ca.mtimes(R, ca.DM(R_BL))
    r_l = contact_offsets_expr(prm)[side]
    E = r + ca.mtimes(R0l, r_l)
    R0f = ca.mtimes(R0l, ca.DM(R_L_TOOL[side]))
    return R0f, E - prm["pad_offset"] * R0f[:, 2]


def flange_base_expr(R, r, side: int, prm, Rb: np.ndarray, pb: np.ndarray):
    """Flange pose (4x4) in base frame j."""
    R0f, pf = flange_world_expr(R, r, side, prm)
    RbT = ca.DM(Rb.T)
    return ca.vertcat(ca.horzcat(ca.mtimes(RbT, R0f), ca.mtimes(RbT, pf - ca.DM(pb))),
                      ca.horzcat(0, 0, 0, 1))


def twist_base_expr(R, r, r_dot, omega, side: int, prm, Rb: np.ndarray):
    """xi_j = [velocity of the flange origin; omega] in base frame j (6,)."""
    _, pf = flange_world_expr(R, r, side, prm)
    v = r_dot + ca.cross(omega, pf - r)
    RbT = ca.DM(Rb.T)
    return ca.vertcat(ca.mtimes(RbT, v), ca.mtimes(RbT, omega))


# ---------------------------------------------------------------------------------------
# The model bundle (symbolic in p) and the IK branch choice
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Model:
    """CasADi Functions of one scenario's frozen data, symbolic in the parameters p."""

    path: ca.Function
    motion: ca.Function
    fk: ca.Function
    jac: ca.Function
    ik: ca.Function
    flange_base: ca.Function  # (s, p) -> T_l (4x4), T_r (4x4) in base frames
    wrench: ca.Function       # (s, sd, sdd, fp, p) -> f_{l,r}, t_{l,r} on F_l, then in F_0
    no_slip: ca.Function      # (s, sd, sdd, fp, p) -> 8
    qdot_jinv: ca.Function    # (q_l, q_r, s, sd, p) -> 12
    kin_res: ca.Function      # (q_l, q_r, s, sd, v (12), p) -> J v - xi (12)
    qpath: ca.Function        # (s, p) -> q (12), dq/ds (12)
    branch: tuple[int, int]
    centres: np.ndarray       # (2, 6)
    eps: float


def _build_model(scn, eps: float) -> _Model:
    position = np.asarray(scn.position, dtype=float)
    euler = np.asarray(scn.euler_xyz, dtype=float)
    path = path_function(position, euler, int(scn.degree))
    motion = motion_function(path)
    q = ca.SX.sym("q", 6)
    T = ca.SX.sym("T", 4, 4)
    fk = ca.Function("fk", [q], [fk_expr(q)], ["q"], ["T"])
    jac = ca.Function("jacobian", [q], [jacobian_expr(q)], ["q"], ["J"])
    ik = ca.Function("ik", [T], [ca.horzcat(*[ik_expr(T, b) for b in range(8)]).T], ["T"], ["Q"])

    p = ca.SX.sym("p", len(PARAM_NAMES))
    prm = _unpack(p)
    s, sd, sdd, fp = (ca.SX.sym(n) for n in ("s", "s_dot", "s_ddot", "f_p"))
    r, r_dot, r_ddot, R, omega, omega_dot = motion(s, sd, sdd)
    bases = [_base_np(scn, j) for j in (0, 1)]
    Tb = [flange_base_expr(R, r, j, prm, *bases[j]) for j in (0, 1)]
    flange_base = ca.Function("flange_base", [s, p], Tb, ["s", "p"], ["T_l", "T_r"])
    w = wrenches_expr(R, r_ddot, omega, omega_dot, fp, prm)
    keys = ["f_l_local", "f_r_local", "t_l_local", "t_r_local", "f_l", "f_r", "t_l", "t_r"]
    wrench = ca.Function("wrench", [s, sd, sdd, fp, p], [w[k] for k in keys],
                         ["s", "s_dot", "s_ddot", "f_p", "p"], keys)
    no_slip = ca.Function("no_slip", [s, sd, sdd, fp, p], [no_slip_expr(w, prm, eps)],
                          ["s", "s_dot", "s_ddot", "f_p", "p"], ["g"])
    ql, qr = ca.SX.sym("q_l", 6), ca.SX.sym("q_r", 6)
    v = ca.SX.sym("v", 12)
    qd, res = [], []
    for j, qj in ((0, ql), (1, qr)):
        xi = twist_base_expr(R, r, r_dot, omega, j, prm, bases[j][0])
        Jq = jacobian_expr(qj)
        qd.append(ca.solve(Jq, xi))
        res.append(ca.mtimes(Jq, v[6 * j:6 * j + 6]) - xi)
    qdot_jinv = ca.Function("qdot_jinv", [ql, qr, s, sd, p], [ca.vertcat(*qd)],
                            ["q_l", "q_r", "s", "s_dot", "p"], ["q_dot"])
    kin_res = ca.Function("kin_res", [ql, qr, s, sd, v, p], [ca.vertcat(*res)],
                          ["q_l", "q_r", "s", "s_dot", "v", "p"], ["res"])

    branch, centres = _choose_branches(scn, ik, flange_base, jac)
    qs = []
    for j in (0, 1):
        raw = ik_expr(Tb[j], branch[j])
        qs.append(ca.vertcat(*[_wrap_to(raw[i], float(centres[j, i])) for i in range(6)]))
    qv = ca.vertcat(*qs)
    qpath = ca.Function("qpath", [s, p], [qv, ca.jacobian(qv, s)], ["s", "p"], ["q", "dq_ds"])
    return _Model(path, motion, fk, jac, ik, flange_base, wrench, no_slip, qdot_jinv,
                  kin_res, qpath,
                  branch, centres, eps)


def _choose_branches(scn, ik: ca.Function, flange_base: ca.Function, jac: ca.Function,
                     n_samples: int = 1001) -> tuple[tuple[int, int], np.ndarray]:
    """IK branch per arm and the re-centring angles (2, 6) (see the module docstring)."""
    p = scenario_params(scn)
    ss = np.linspace(0.0, 1.0, n_samples)
    fb = flange_base.map(n_samples)
    Tl, Tr = fb(ss[None, :], p)
    Tl, Tr = np.asarray(Tl).reshape(4, n_samples, 4), np.asarray(Tr).reshape(4, n_samples, 4)
    seeds = [np.asarray(scn.q0_left, dtype=float), np.asarray(scn.q0_right, dtype=float)]
    has_seeds = bool(getattr(scn, "has_seeds", False))
    branches, centres = [], np.zeros((2, 6))
    for j, Tj in enumerate((Tl, Tr)):
        Q = np.stack([np.asarray(ik(Tj[:, k, :])) for k in range(n_samples)])  # (n, 8, 6)
        good = [b for b in range(8) if np.all(np.isfinite(Q[:, b, :]))]
        if not good:
            raise ValueError(f"{scn.source}: arm {'lr'[j]}: no IK branch reaches the whole path")
        if has_seeds:
            def dist(b):
                d = seeds[j] - Q[0, b]
                return np.linalg.norm(d - 2 * np.pi * np.round(d / (2 * np.pi)))
            cand = [b for b in range(8) if np.all(np.isfinite(Q[0, b]))]
            b = min(cand, key=dist)
            if b not in good:
                raise ValueError(f"{scn.source}: arm {'lr'[j]}: the seeded IK branch {b} "
                                 "does not reach the whole path")
        else:
            def smin(b):
                return min(np.linalg.svd(np.asarray(jac(Q[k, b])), compute_uv=False)[-1]
                           for k in range(0, n_samples, 10))
            b = max(good, key=smin)
        traj = np.unwrap(Q[:, b, :], axis=0)
        if has_seeds:
            d = seeds[j] - traj[0]
            traj = traj + 2 * np.pi * np.round(d / (2 * np.pi))
        lo, hi = traj.min(0), traj.max(0)
        if np.any(hi - lo > 2 * np.pi - 0.2):
            raise ValueError(f"{scn.source}: arm {'lr'[j]}: a joint turns by almost 2 pi")
        branches.append(b)
        centres[j] = 0.5 * (lo + hi)
    return (branches[0], branches[1]), centres


def _frozen_key(scn) -> tuple:
    """The scenario data frozen into a build (not NLP parameters)."""
    arr = lambda x: tuple(np.round(np.asarray(x, dtype=float).ravel(), 12))  # noqa: E731
    return (int(scn.degree), arr(scn.position), arr(scn.euler_xyz), arr(scn.left_base_xyz),
            arr(scn.left_base_rpy), arr(scn.right_base_xyz), arr(scn.right_base_rpy),
            arr(scn.q0_left), arr(scn.q0_right), bool(getattr(scn, "has_seeds", False)))


# ---------------------------------------------------------------------------------------
# Numeric model functions for cross-checks
# ---------------------------------------------------------------------------------------


def casadi_model_functions(scn, eps: float = 1e-3) -> dict[str, ca.Function]:
    """CasADi Functions of the model with the scenario's numbers baked in.

    - ``path``: s -> r, r', r'', theta, theta', theta'' (3 each)
    - ``motion``: (s, s_dot, s_ddot) -> r, r_dot, r_ddot, R (3x3), omega, omega_dot
    - ``contact_forces``: (s, s_dot, s_ddot, f_p) -> f_l_local, f_r_local, t_l_local,
      t_r_local (3 each, on F_l), then f_l, f_r, t_l, t_r (F_0)
    - ``no_slip``: (s, s_dot, s_ddot, f_p) -> (8,) rows of :data:`NO_SLIP_ROWS`
    - ``joint_velocities``: (q_l, q_r, s, s_dot) -> (12,) J^-1 xi
    - ``joint_velocities_ik``: (s, s_dot) -> (12,) (dq/ds) s_dot along the followed branch
    - ``q_path``: s -> q (12,) on the followed IK branch, dq/ds (12,)
    - ``flange_base``: s -> T_l, T_r (4x4 flange poses in the base frames)
    - ``fk``: q -> T (4x4, base frame); ``jacobian``: q -> J (6x6); ``ik``: T -> (8, 6)
    """
    mdl = _build_model(scn, eps)
    return _numeric_functions(mdl, scenario_params(scn))


def _numeric_functions(mdl: _Model, pnum: np.ndarray) -> dict[str, ca.Function]:
    P = ca.DM(pnum)
    s, sd, sdd, fp = (ca.SX.sym(n) for n in ("s", "s_dot", "s_ddot", "f_p"))
    ql, qr = ca.SX.sym("q_l", 6), ca.SX.sym("q_r", 6)
    out = dict(path=mdl.path, motion=mdl.motion, fk=mdl.fk, jacobian=mdl.jac, ik=mdl.ik)
    out["contact_forces"] = ca.Function(
        "contact_forces", [s, sd, sdd, fp], mdl.wrench(s, sd, sdd, fp, P),
        ["s", "s_dot", "s_ddot", "f_p"], mdl.wrench.name_out())
    out["no_slip"] = ca.Function("no_slip", [s, sd, sdd, fp], [mdl.no_slip(s, sd, sdd, fp, P)],
                                 ["s", "s_dot", "s_ddot", "f_p"], ["g"])
    out["joint_velocities"] = ca.Function(
        "joint_velocities", [ql, qr, s, sd], [mdl.qdot_jinv(ql, qr, s, sd, P)],
        ["q_l", "q_r", "s", "s_dot"], ["q_dot"])
    q, dq = mdl.qpath(s, P)
    out["joint_velocities_ik"] = ca.Function("joint_velocities_ik", [s, sd], [dq * sd],
                                             ["s", "s_dot"], ["q_dot"])
    out["q_path"] = ca.Function("q_path", [s], [q, dq], ["s"], ["q", "dq_ds"])
    out["flange_base"] = ca.Function("flange_base", [s], mdl.flange_base(s, P), ["s"],
                                     ["T_l", "T_r"])
    return out


# ---------------------------------------------------------------------------------------
# The NLP
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class CasadiSolution:
    """Result of one IPOPT solve of the OCP."""

    status: str
    """"converged" | "infeasible" | "max_iterations" | "time_limit" | "failed"."""
    message: str
    """IPOPT's return status text (with the certificate's reason, or the limit and the
    violation of the returned point, when those decided the status)."""
    variant: str
    formulation: str
    N: int
    substeps: int
    t_e: float
    """s, final time."""
    objective: float
    """value of the cost integral (29a)."""
    x: np.ndarray
    """(N+1, 6 or 18) node states in the paper's order [s, f_p, s_dot, f_p_dot, s_ddot,
    f_p_ddot, q_l, q_r]."""
    u: np.ndarray
    """(N, 2) controls [s''', f_p'''] (f_p''' = 0 for const)."""
    lam_g: np.ndarray
    lam_x: np.ndarray
    iterations: int
    solve_time_s: float
    build_time_s: float
    max_violation: float = float("nan")
    """largest bound or constraint violation at the returned point (IPOPT's scaling aside)."""
    w: np.ndarray | None = None
    """raw decision vector (for warm starts of the same built problem)."""
    certificate: StaticCertificate | None = None
    """the static certificate when it, not IPOPT, decided the status (no NLP was solved:
    t_e, objective, x and u are NaN)."""


class _BestIterate(ca.Callback):
    """IPOPT iteration callback that keeps the best iterate of a solve.

    Best: the smallest bound-and-constraint violation, and among iterates within
    ``feas_tol`` of feasible the lowest objective. A solve stopped by a limit returns it.
    Its cost is two array copies and a max per iteration (a few percent of an IPOPT
    iteration of the N = 100 problems at most).
    """

    def __init__(self, n_w: int, n_g: int, n_p: int, feas_tol: float = 1e-6):
        ca.Callback.__init__(self)
        self.n = {"x": n_w, "lam_x": n_w, "g": n_g, "lam_g": n_g, "lam_p": n_p, "f": 1}
        self.feas_tol = feas_tol
        self.bounds = None
        self.best = None
        self.construct("best_iterate", {})

    def reset(self, lbw, ubw, lbg, ubg):
        self.bounds, self.best = (lbw, ubw, lbg, ubg), None
        self._index = {ca.nlpsol_out(k): k for k in range(ca.nlpsol_n_out())}

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        if self.bounds is not None:
            i = self._index
            x, g = arg[i["x"]].full().ravel(), arg[i["g"]].full().ravel()
            f = float(arg[i["f"]])
            viol = _violation(x, g, *self.bounds)
            key = (max(viol, self.feas_tol), f)
            if np.isfinite(viol) and np.isfinite(f) and (self.best is None or key < self.best[0]):
                self.best = (key, viol, f, x)
        return [0]


def _violation(w, gv, lbw, ubw, lbg, ubg) -> float:
    """Largest bound or constraint violation of the point (w, g(w))."""
    return max(float(np.max(np.maximum(lbw - w, 0.0), initial=0.0)),
               float(np.max(np.maximum(w - ubw, 0.0), initial=0.0)),
               float(np.max(np.maximum(lbg - gv, 0.0), initial=0.0)),
               float(np.max(np.maximum(gv - ubg, 0.0), initial=0.0)))


@dataclasses.dataclass
class CasadiOCP:
    """A built NLP of the OCP for one (frozen scenario data, variant, formulation, N, M)."""

    variant: str
    formulation: str
    N: int
    substeps: int
    eps: float
    key: tuple
    model: _Model
    nlp: dict
    layout: dict
    ipopt_options: dict
    build_time_s: float
    oracle: dict = dataclasses.field(default_factory=dict)
    """custom grad_f, jac_g, hess_lag Functions handed to nlpsol."""
    blocks: dict = dataclasses.field(default_factory=dict)
    """the per-block SX Functions (value, gradient, Jacobian, Hessian) the NLP is made of."""
    solvers: dict = dataclasses.field(default_factory=dict)
    callbacks: dict = dataclasses.field(default_factory=dict)
    """the :class:`_BestIterate` of each cached solver (kept alive with it)."""

    def solver(self, print_level: int = 0, limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL,
               warm: bool = False):
        """The nlpsol instance for these options (created once, then cached).

        ``limits``: IPOPT's iteration and time limits (:class:`jaxgrasp.limits.SolveLimits`).

        ``warm``: IPOPT's warm-start mode (initial point, multipliers and a small barrier
        parameter taken from a previous solution), for a sequence of nearby problems.
        """
        k = (int(print_level), limits, float(tol), bool(warm))
        if k not in self.solvers:
            t0 = time.perf_counter()
            opts = ipopt_options(limits, tol, print_level)
            if warm:
                opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                             **{f"ipopt.warm_start_{n}": 1e-9 for n in (
                                 "bound_push", "bound_frac", "slack_bound_push",
                                 "slack_bound_frac", "mult_bound_push")}})
            opts.update(self.oracle)
            opts.update({(k2 if "." in k2 or k2 in ("expand", "print_time") else "ipopt." + k2): v
                         for k2, v in self.ipopt_options.items()})
            cb = _BestIterate(self.layout["n_w"], self.layout["n_g"], len(PARAM_NAMES))
            opts["iteration_callback"] = cb
            self.callbacks[k] = cb
            self.solvers[k] = (ca.nlpsol("ocp", "ipopt", self.nlp, opts), time.perf_counter() - t0)
        return self.solvers[k]


def _check_args(variant: str, formulation: str, N: int, substeps: int) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r}: expected one of {VARIANTS}")
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation = {formulation!r}: expected one of {FORMULATIONS}")
    if int(N) < 2:
        raise ValueError(f"N = {N}: need at least 2 intervals")
    if int(substeps) < 1:
        raise ValueError(f"substeps = {substeps}: need at least 1")


def build_casadi_ocp(scn, variant: str = "const", formulation: str = "reduced", N: int = 100,
                     substeps: int = 1, eps: float = 1e-3,
                     ipopt_options: dict | None = None) -> CasadiOCP:
    """Build the multiple-shooting NLP of the OCP once (see the module docstring).

    Structure. The NLP is a chain of identical blocks. Reduced formulation: block k is
    interval k, z_k = [x_k, u_k, t_e (, f_p for const)], its rows the RK4 end state - x_{k+1},
    the node-k rows and the rows at the M-1 interior RK4 points. Full formulation: one
    block per RK4 sub-step (N M blocks), z = [x, u_k, K, t_e (, f_p)] with the sub-step start
    state x lifted to a decision variable (so the sub-step blocks couple only through the
    state, which keeps the KKT system sparse) and the four RK4 slopes K_1..K_4 of q lifted
    too, with the rows J(q_stage) K_i - xi(stage) = 0: K_i = J^-1 xi exactly as in explicit
    RK4, without a symbolic 6x6 inverse; the joint-speed bounds act on K_1 (the slope at
    the node or sub-step point) and on an extra V_N = J(q_N)^-1 xi_N. The discretisation
    (hence the optimum) is the same as without lifting.

    Derivatives. Each block's cost, rows and their first and second derivatives are SX
    Functions of one block, mapped over the blocks; the expensive rows (no-slip, joint
    speeds, kinematic residuals) see z only through 4 or 26 point variables y, so their
    derivatives are formed in y and chained through y(z) by hand. The NLP's gradient,
    constraint Jacobian and Lagrangian Hessian are assembled from the block derivatives by
    constant sparse sums and handed to nlpsol (``grad_f``, ``jac_g``, ``hess_lag``): the
    same exact derivatives CasADi would build, in seconds instead of minutes and GBs.

    ``ipopt_options``: extra IPOPT options (names with or without the ``ipopt.`` prefix),
    merged over the defaults (MUMPS, ``sb``).
    """
    _check_args(variant, formulation, N, substeps)
    t0 = time.perf_counter()
    N, M = int(N), int(substeps)
    mdl = _build_model(scn, eps)
    full = formulation == "full"
    const = variant == "const"
    ns = 3 if const else 6            # internal (s, f_p) state size
    nq = 12 if full else 0
    nx, nu = ns + nq, 1 if const else 2
    nc = 1 if const else 0
    Ms = M if full else 1             # lifted state points per interval
    nb = N * Ms                       # number of blocks
    nKb = 48 if full else 0           # lifted RK4 slopes of q per block

    p = ca.SX.sym("p", len(PARAM_NAMES))
    prm = _unpack(p)

    def sfp(xx, fp_):
        """(s, s_dot, s_ddot, f_p) of an internal state."""
        if const:
            return xx[0], xx[1], xx[2], fp_
        return xx[0], xx[2], xx[4], xx[1]

    def rhs_s(xx, u):
        if const:
            return ca.vertcat(xx[1], xx[2], u[0])
        return ca.vertcat(xx[2], xx[3], xx[4], xx[5], u[0], u[1])

    # --- point functions: rows that depend on z only through a few point variables y ----
    def point_function(with_fp: bool) -> ca.Function:
        """y = [s, s_dot, s_ddot, f_p] -> no-slip (8) [, joint speeds (12), reduced] [, f_p]."""
        y = ca.SX.sym("y", 4)
        rows = [mdl.no_slip(y[0], y[1], y[2], y[3], p)]
        if not full:
            rows.append(mdl.qpath(y[0], p)[1] * y[1])
        if with_fp:
            rows.append(y[3])
        return ca.Function("pt", [y, p], [ca.vertcat(*rows)])

    def kin_function() -> ca.Function:
        """y = [q_l, q_r, s, s_dot, v] -> J(q) v - xi (12)."""
        y = ca.SX.sym("y", 26)
        return ca.Function("kin", [y, p], [mdl.kin_res(y[:6], y[6:12], y[12], y[13], y[14:], p)])

    PT_node, PT_int, PT_kin = point_function(False), point_function(not const), kin_function()
    derivs = {}
    for name, Fp in (("node", PT_node), ("int", PT_int), ("kin", PT_kin)):
        y = ca.SX.sym("y", Fp.size1_in(0))
        out = Fp(y, p)
        lam_y = ca.SX.sym("lam", out.size1())
        derivs[name] = (
            Fp,
            ca.Function(name + "_jac", [y, p], [ca.densify(ca.jacobian(out, y))]),
            ca.Function(name + "_hess", [y, p, lam_y],
                        [ca.densify(ca.hessian(ca.dot(lam_y, out), y)[0])]),
        )

    def y_point(xx, fp_):
        return ca.vertcat(*sfp(xx, fp_))

    class _Block:
        """Rows of one block: cheap rows (AD directly) and point rows (chain rule)."""

        def __init__(self, zz):
            self.z, self.cheap, self.points = zz, [], []   # points: (kind, y(z))

        def rows(self):
            out = list(self.cheap)
            out += [derivs[k][0](yv, p) for k, yv in self.points]
            return ca.vertcat(*out) if out else ca.SX.zeros(0, 1)

        def derivatives(self, cost_expr, lam_f_, lam_):
            """(Jacobian of the rows, triu Hessian of lam_f cost + lam' rows) in z."""
            zz = self.z
            ncheap = sum(c.size1() for c in self.cheap)
            cheap = ca.vertcat(*self.cheap) if self.cheap else ca.SX.zeros(0, 1)
            J_rows = [ca.jacobian(cheap, zz)] if ncheap else []
            L = ca.SX(0)
            if cost_expr is not None:
                L = L + lam_f_ * cost_expr
            if ncheap:
                L = L + ca.dot(lam_[:ncheap], cheap)
            H = ca.hessian(L, zz)[0]
            o = ncheap
            for kind, yv in self.points:
                Fp, Fj, Fh = derivs[kind]
                nr = Fp.size1_out(0)
                lj = lam_[o:o + nr]
                o += nr
                Dy = ca.jacobian(yv, zz)
                Jp = Fj(yv, p)
                J_rows.append(ca.mtimes(Jp, Dy))
                H = H + ca.mtimes([Dy.T, Fh(yv, p, lj), Dy])
                musym = ca.SX.sym("mu", yv.size1())
                Hy = ca.hessian(ca.dot(musym, yv), zz)[0]
                if Hy.nnz():
                    H = H + ca.substitute(Hy, musym, ca.mtimes(Jp.T, lj))
            return ca.vertcat(*J_rows), ca.triu(H)

    def make_block(node: bool):
        """Reduced: a whole interval (M RK4 steps); full: one RK4 step, slopes lifted."""
        nz = nx + nu + nKb + 1 + nc
        z = ca.SX.sym("z", nz)
        x, u = z[:nx], z[nx:nx + nu]
        K = z[nx + nu:nx + nu + nKb]
        te = z[nx + nu + nKb]
        fp = z[nz - 1] if const else None
        dt = te / (N * M)
        steps = 1 if full else M
        blk = _Block(z)
        xs, pts, kin_pts = x, [], []
        for j in range(steps):
            if full:
                Ki = [K[12 * i:12 * i + 12] for i in range(4)]
                kk, xst = [], xs
                for i in range(4):
                    if i > 0:
                        xst = xs + (0.5 if i < 3 else 1.0) * dt * ca.vertcat(kk[-1], Ki[i - 1])
                    s_, sd_, _, _ = sfp(xst, fp)
                    kin_pts.append(ca.vertcat(xst[ns:ns + 12], s_, sd_, Ki[i]))
                    kk.append(rhs_s(xst, u))
                ks = [ca.vertcat(kk[i], Ki[i]) for i in range(4)]
            else:
                k1 = rhs_s(xs, u)
                k2 = rhs_s(xs + 0.5 * dt * k1, u)
                k3 = rhs_s(xs + 0.5 * dt * k2, u)
                k4 = rhs_s(xs + dt * k3, u)
                ks = [k1, k2, k3, k4]
            xs = xs + dt / 6.0 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
            if j < steps - 1:
                pts.append(xs)
        tau = dt * steps                                     # time span of the block
        if const:
            cost = tau * (1.0 + prm["k1"] * fp + prm["k2"] * ca.sumsqr(u))
        else:   # exact: f_p is a cubic in t on the block
            int_fp = x[1] * tau + x[3] * tau**2 / 2 + x[5] * tau**3 / 6 + u[1] * tau**4 / 24
            cost = tau * (1.0 + prm["k2"] * ca.sumsqr(u)) + prm["k1"] * int_fp
        blk.cheap.append(xs)                                   # end state (defect rows)
        blk.points += [("kin", yv) for yv in kin_pts]          # J K - xi at the RK4 stages
        blk.points.append(("node" if node else "int", y_point(x, fp)))
        blk.points += [("int", y_point(q_, fp)) for q_ in pts]  # interior RK4 points
        return z, cost, blk

    # --- global layout -------------------------------------------------------------------
    i0 = 1 + nc
    iU = i0 + nx * (nb + 1)
    iK = iU + nu * N
    iV = iK + nKb * nb
    n_w = iV + (12 if full else 0)
    b_all = np.arange(nb)
    fam_blocks = [b_all[b_all % Ms == 0]]
    if Ms > 1:
        fam_blocks.append(b_all[b_all % Ms != 0])

    nzs = lambda A: ca.vertcat(*A.nonzeros()) if A.nnz() else ca.DM.zeros(0, 1)  # noqa: E731

    def coo(sp):
        r, c = sp.get_triplet()
        return np.asarray(r, dtype=np.int64), np.asarray(c, dtype=np.int64)

    families = []
    row = 0
    for fi, B in enumerate(fam_blocks):
        z, cost, blk = make_block(node=(fi == 0))
        nz = z.size1()
        e = blk.rows()
        ne = e.size1()
        lam_f, lam = ca.SX.sym("lam_f"), ca.SX.sym("lam", ne)
        JE, HE = blk.derivatives(cost, lam_f, lam)
        idx = np.zeros((nz, len(B)), dtype=np.int64)
        idx[:nx] = i0 + nx * B[None, :] + np.arange(nx)[:, None]
        idx[nx:nx + nu] = iU + nu * (B[None, :] // Ms) + np.arange(nu)[:, None]
        idx[nx + nu:nx + nu + nKb] = iK + nKb * B[None, :] + np.arange(nKb)[:, None]
        idx[nx + nu + nKb] = 0
        if const:
            idx[nz - 1] = 1
        families.append(dict(
            B=B, nz=nz, ne=ne, row0=row, idx=idx, JE_sp=JE.sparsity(), HE_sp=HE.sparsity(),
            nxt=i0 + nx * (B[None, :] + 1) + np.arange(nx)[:, None],
            val=ca.Function("blk_val", [z, p], [e]),
            cost=ca.Function("blk_cost", [z, p], [cost]),
            grad=ca.Function("blk_grad", [z, p], [ca.densify(ca.gradient(cost, z))]),
            jac=ca.Function("blk_jac", [z, p], [nzs(JE)]),
            hess=ca.Function("blk_hess", [z, p, lam_f, lam], [nzs(HE)]),
            n_int=len(blk.points) - (4 * (1 if full else 0)) - 1,
        ))
        row += ne * len(B)

    # node-N block: [x_N (, V_N) (, f_p)] -> [kinematic residual (full); node rows]
    nzN = nx + (12 if full else 0) + nc
    zN = ca.SX.sym("zN", nzN)
    xN = zN[:nx]
    fpN = zN[nzN - 1] if const else None
    blkN = _Block(zN)
    if full:
        s_, sd_, _, _ = sfp(xN, fpN)
        blkN.points.append(("kin", ca.vertcat(xN[ns:ns + 12], s_, sd_, zN[nx:nx + 12])))
    blkN.points.append(("node", y_point(xN, fpN)))
    eN = blkN.rows()
    neN = eN.size1()
    lamN = ca.SX.sym("lamN", neN)
    JEN, HEN = blkN.derivatives(None, 0, lamN)
    idxN = np.concatenate([i0 + nx * nb + np.arange(nx), iV + np.arange(12 if full else 0),
                           [1] if const else []]).astype(np.int64)
    rowN = row
    n_g = rowN + neN
    FN_val = ca.Function("blkN", [zN, p], [eN])
    FN_jac = ca.Function("blkN_jac", [zN, p], [nzs(JEN)])
    FN_hes = ca.Function("blkN_hess", [zN, p, lamN], [nzs(HEN)])

    def assembler(nr, nc_, rows_, cols_):
        """(Sparsity, A): global sparsity of the triplets and the sparse 0/1 sum matrix."""
        key = cols_ * nr + rows_
        uk, inv = np.unique(key, return_inverse=True)
        sp = ca.Sparsity.triplet(nr, nc_, (uk % nr).tolist(), (uk // nr).tolist())
        A = ca.DM(ca.Sparsity.triplet(len(uk), len(key), inv.tolist(),
                                      list(range(len(key)))), 1.0)
        return sp, A

    J_rows, J_cols, H_i, H_j, G_rows = [], [], [], [], []
    for fam in families:
        rb = fam["row0"] + fam["ne"] * np.arange(len(fam["B"]))
        jr, jc = coo(fam["JE_sp"])
        J_rows.append((rb[None, :] + jr[:, None]).ravel(order="F"))
        J_cols.append(fam["idx"][jc, :].ravel(order="F"))
        hr, hc = coo(fam["HE_sp"])
        H_i.append(fam["idx"][hr, :].ravel(order="F"))
        H_j.append(fam["idx"][hc, :].ravel(order="F"))
        G_rows.append(fam["idx"].ravel(order="F"))
    jr, jc = coo(JEN.sparsity())
    J_rows.append(rowN + jr)
    J_cols.append(idxN[jc])
    for fam in families:    # the -I of the next state in the defect rows
        rb = fam["row0"] + fam["ne"] * np.arange(len(fam["B"]))
        J_rows.append((rb[None, :] + np.arange(nx)[:, None]).ravel(order="F"))
        J_cols.append(fam["nxt"].ravel(order="F"))
    hr, hc = coo(HEN.sparsity())
    H_i.append(idxN[hr])
    H_j.append(idxN[hc])
    J_sp, J_A = assembler(n_g, n_w, np.concatenate(J_rows), np.concatenate(J_cols))
    gi, gj = np.concatenate(H_i), np.concatenate(H_j)
    H_sp, H_A = assembler(n_w, n_w, np.minimum(gi, gj), np.maximum(gi, gj))
    g_rows = np.concatenate(G_rows)
    G_A = ca.DM(ca.Sparsity.triplet(n_w, len(g_rows), g_rows.tolist(),
                                    list(range(len(g_rows)))), 1.0)

    # --- MX oracle -------------------------------------------------------------------------
    W = ca.MX.sym("w", n_w)
    P = ca.MX.sym("p", len(PARAM_NAMES))
    LF = ca.MX.sym("lam_f")
    LG = ca.MX.sym("lam_g", n_g)
    ZN = W[idxN.tolist()]
    f_parts, g_parts, gr_parts, jv_parts, jv_lin, hv_parts = [], [], [], [], [], []
    for fam in families:
        nB = len(fam["B"])
        Z = ca.reshape(W[fam["idx"].ravel(order="F").tolist()], fam["nz"], nB)
        Xn = ca.reshape(W[fam["nxt"].ravel(order="F").tolist()], nx, nB)
        f_parts.append(ca.sum2(fam["cost"].map(nB)(Z, P)))
        E = fam["val"].map(nB)(Z, P)
        g_parts.append(ca.vec(ca.vertcat(E[:nx, :] - Xn, E[nx:, :])))
        gr_parts.append(ca.vec(fam["grad"].map(nB)(Z, P)))
        jv_parts.append(ca.vec(fam["jac"].map(nB)(Z, P)))
        jv_lin.append(-ca.DM.ones(nx * nB))
        lam_blk = ca.reshape(LG[fam["row0"]:fam["row0"] + fam["ne"] * nB], fam["ne"], nB)
        hv_parts.append(ca.vec(fam["hess"].map(nB)(Z, P, LF, lam_blk)))
    f_mx = ca.densify(sum(f_parts[1:], f_parts[0]))
    g_mx = ca.densify(ca.vertcat(*g_parts, FN_val(ZN, P)))
    grad = ca.densify(ca.mtimes(G_A, ca.vertcat(*gr_parts)))  # IPOPT reads a dense gradient
    jvals = ca.vertcat(*jv_parts, FN_jac(ZN, P), *jv_lin)
    jac = ca.MX(J_sp, ca.densify(ca.mtimes(J_A, jvals)))
    hvals = ca.vertcat(*hv_parts, FN_hes(ZN, P, LG[rowN:]))
    hess = ca.MX(H_sp, ca.densify(ca.mtimes(H_A, hvals)))
    nlp = {"x": W, "p": P, "f": f_mx, "g": g_mx}
    oracle = dict(
        grad_f=ca.Function("grad_f", [W, P], [f_mx, grad], ["x", "p"], ["f", "grad_f_x"]),
        jac_g=ca.Function("jac_g", [W, P], [g_mx, jac], ["x", "p"], ["g", "jac_g_x"]),
        hess_lag=ca.Function("hess_lag", [W, P, LF, LG], [hess],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    )
    layout = dict(ns=ns, nq=nq, nx=nx, nu=nu, nKb=nKb, Ms=Ms, nb=nb, i0=i0, iU=iU, iK=iK,
                  iV=iV, n_w=n_w, n_g=n_g, n_pt=PT_node.size1_out(0),
                  n_pti=PT_int.size1_out(0),
                  families=[dict(n_blocks=len(f["B"]), ne=f["ne"], node=(i == 0),
                                 n_int=f["n_int"]) for i, f in enumerate(families)])
    key = (variant, formulation, N, M, float(eps), _frozen_key(scn))
    blocks = {f"fam{i}_{k}": families[i][k] for i in range(len(families))
              for k in ("val", "cost", "grad", "jac", "hess")}
    blocks.update(valN=FN_val, jacN=FN_jac, hessN=FN_hes)
    ocp = CasadiOCP(variant, formulation, N, M, float(eps), key, mdl, nlp, layout,
                    dict(ipopt_options or {}), 0.0, oracle=oracle, blocks=blocks)
    ocp.solver()  # default options, so build time includes nlpsol's set-up
    ocp.build_time_s = time.perf_counter() - t0
    return ocp


# ---------------------------------------------------------------------------------------
# Bounds, initial guess and solve
# ---------------------------------------------------------------------------------------


def _bounds(ocp: CasadiOCP, scn, q0: np.ndarray | None):
    L = ocp.layout
    N, nx, nu, ns, nb, Ms = ocp.N, L["nx"], L["nu"], L["ns"], L["nb"], L["Ms"]
    const, full = ocp.variant == "const", ocp.formulation == "full"
    fmin, fmax = float(np.asarray(scn.fp_min)), float(np.asarray(scn.fp_max))
    jerk = np.asarray(scn.jerk_max, dtype=float)
    qd12 = np.tile(np.asarray(scn.qdot_max, dtype=float), 2)
    inf = np.inf
    lbw, ubw = np.full(L["n_w"], -inf), np.full(L["n_w"], inf)
    lbw[0], ubw[0] = 0.05, 500.0
    if const:
        lbw[1], ubw[1] = fmin, fmax
    lx, ux = np.full((nx, nb + 1), -inf), np.full((nx, nb + 1), inf)
    lx[0], ux[0] = 0.0, 1.0
    if not const:
        lx[1], ux[1] = fmin, fmax
    for i in ([0, 1, 2] if const else [0, 2, 3, 4, 5]):     # s and rates at t = 0
        lx[i, 0] = ux[i, 0] = 0.0
    lx[0, nb] = ux[0, nb] = 1.0
    for i in ([1, 2] if const else [2, 3, 4, 5]):           # rates at t_e
        lx[i, nb] = ux[i, nb] = 0.0
    if full:
        lx[ns:, 0] = ux[ns:, 0] = q0
    lbw[L["i0"]:L["iU"]] = lx.ravel(order="F")
    ubw[L["i0"]:L["iU"]] = ux.ravel(order="F")
    ju = np.tile(jerk[:nu], N)
    lbw[L["iU"]:L["iK"]], ubw[L["iU"]:L["iK"]] = -ju, ju
    if full:                       # K_1 of every sub-step = q_dot at its start point
        lk, uk = np.full((48, nb), -inf), np.full((48, nb), inf)
        lk[:12], uk[:12] = -qd12[:, None], qd12[:, None]
        lbw[L["iK"]:L["iV"]], ubw[L["iK"]:L["iV"]] = lk.ravel(order="F"), uk.ravel(order="F")
        lbw[L["iV"]:], ubw[L["iV"]:] = -qd12, qd12
    # rows of a block: defect (nx), kinematic residuals (48, full), its point, interior points
    pt_l, pt_u = np.full(8, -inf), np.zeros(8)
    if not full:
        pt_l, pt_u = np.append(pt_l, -qd12), np.append(pt_u, qd12)
    in_l, in_u = pt_l, pt_u
    if L["n_pti"] > L["n_pt"]:
        in_l, in_u = np.append(in_l, fmin), np.append(in_u, fmax)
    zr = np.zeros(nx + L["nKb"])
    lbg, ubg = [], []
    for fam in L["families"]:
        own_l, own_u = (pt_l, pt_u) if fam["node"] else (in_l, in_u)
        bl = np.concatenate([zr, own_l, np.tile(in_l, fam["n_int"])])
        bu = np.concatenate([zr, own_u, np.tile(in_u, fam["n_int"])])
        assert bl.size == fam["ne"]
        lbg.append(np.tile(bl, fam["n_blocks"]))
        ubg.append(np.tile(bu, fam["n_blocks"]))
    zN = np.zeros(12 if full else 0)
    lbg = np.concatenate(lbg + [zN, pt_l])
    ubg = np.concatenate(ubg + [zN, pt_u])
    assert lbg.size == L["n_g"]
    return lbw, ubw, lbg, ubg


def _static_fp(mdl: _Model, pnum: np.ndarray, ss: np.ndarray) -> np.ndarray:
    """Smallest f_p meeting the no-slip rows at rest at each s (rows affine, slope -1)."""
    g0 = np.asarray(mdl.no_slip.map(len(ss))(ss[None, :], 0.0, 0.0, 0.0, pnum))
    return g0.max(0)


def initial_guess(ocp: CasadiOCP, scn, pnum: np.ndarray | None = None) -> np.ndarray:
    """The deterministic initial guess of the module docstring, as a decision vector."""
    mdl, L, N = ocp.model, ocp.layout, ocp.N
    pnum = scenario_params(scn) if pnum is None else pnum
    nx, nu, ns, nb = L["nx"], L["nu"], L["ns"], L["nb"]
    const = ocp.variant == "const"
    fmin, fmax = float(np.asarray(scn.fp_min)), float(np.asarray(scn.fp_max))
    jerk = np.asarray(scn.jerk_max, dtype=float)
    qdmax = np.asarray(scn.qdot_max, dtype=float)

    poly = lambda t: 10 * t**3 - 15 * t**4 + 6 * t**5        # noqa: E731
    dpoly = lambda t: 30 * t**2 - 60 * t**3 + 30 * t**4      # noqa: E731
    ddpoly = lambda t: 60 * t - 180 * t**2 + 120 * t**3      # noqa: E731
    dddpoly = lambda t: 60 - 360 * t + 360 * t**2            # noqa: E731
    n_s = 401
    tau = np.linspace(0.0, 1.0, n_s)
    ss = poly(tau)
    f0 = float(np.clip(1.25 * _static_fp(mdl, pnum, np.linspace(0, 1, n_s)).max(), fmin, fmax))
    _, dq = mdl.qpath.map(n_s)(ss[None, :], pnum)
    dq = np.abs(np.asarray(dq))                              # (12, n)
    te_q = np.max(dq * dpoly(tau)[None, :] / np.tile(qdmax, 2)[:, None])
    te_j = (60.0 / jerk[0]) ** (1.0 / 3.0)
    te = 1.1 * max(te_q, te_j, 0.1)
    ns_map = mdl.no_slip.map(n_s)
    # slowing down cannot fix rows that fail even at rest (an infeasible scenario)
    g_rest = float(np.asarray(ns_map(ss[None, :], 0.0, 0.0, f0, pnum)).max())
    for _ in range(60 if g_rest <= 0.0 else 0):
        g = np.asarray(ns_map(ss[None, :], dpoly(tau)[None, :] / te,
                              ddpoly(tau)[None, :] / te**2, f0, pnum))
        if np.all(np.isfinite(g)) and g.max() <= 0.0:
            break
        te *= 1.1
    tk = np.linspace(0.0, 1.0, nb + 1)
    X = np.zeros((nx, nb + 1))
    if const:
        X[0], X[1], X[2] = poly(tk), dpoly(tk) / te, ddpoly(tk) / te**2
    else:
        X[0], X[1], X[2], X[4] = poly(tk), f0, dpoly(tk) / te, ddpoly(tk) / te**2
    w0 = np.zeros(L["n_w"])
    if ocp.formulation == "full":
        q, _ = mdl.qpath.map(nb + 1)(X[0][None, :], pnum)
        X[ns:] = np.asarray(q)
        # RK4 stage slopes of q: dq/ds s_dot at the stage times of the polynomial
        off = np.array([0.0, 0.5, 0.5, 1.0])
        tst = ((np.arange(nb)[:, None] + off[None, :]) / nb).ravel()     # (nb * 4,)
        _, dqs = mdl.qpath.map(tst.size)(poly(tst)[None, :], pnum)
        Kg = np.asarray(dqs) * (dpoly(tst) / te)[None, :]  # (12, nb*4)
        w0[L["iK"]:L["iV"]] = Kg.T.ravel()
    tm = (np.arange(N) + 0.5) / N
    U = np.zeros((nu, N))
    U[0] = np.clip(dddpoly(tm) / te**3, -jerk[0], jerk[0])
    w0[0] = te
    if const:
        w0[1] = f0
    w0[L["i0"]:L["iU"]] = X.ravel(order="F")
    w0[L["iU"]:L["iK"]] = U.ravel(order="F")
    return w0


def _unpack_solution(ocp: CasadiOCP, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    L, N = ocp.layout, ocp.N
    nx, nu, ns, nb, Ms = L["nx"], L["nu"], L["ns"], L["nb"], L["Ms"]
    X = w[L["i0"]:L["iU"]].reshape(nb + 1, nx)[::Ms]
    U = w[L["iU"]:L["iK"]].reshape(N, nu)
    full = ocp.formulation == "full"
    x = np.zeros((N + 1, 18 if full else 6))
    if ocp.variant == "const":
        x[:, 0], x[:, 1], x[:, 2], x[:, 4] = X[:, 0], w[1], X[:, 1], X[:, 2]
    else:
        x[:, :6] = X[:, :6]
    if full:
        x[:, 6:] = X[:, ns:]
    u = np.zeros((N, 2))
    u[:, :nu] = U
    return float(w[0]), x, u


def solve_casadi(scn, variant: str = "const", formulation: str = "reduced", N: int = 100,
                 substeps: int = 1, *, built: CasadiOCP | None = None, print_level: int = 0,
                 limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL, eps: float = 1e-3,
                 warm_start: CasadiSolution | None = None) -> CasadiSolution:
    """Solve the OCP with IPOPT (MUMPS) for the scenario's current numbers.

    First the static certificate (:mod:`jaxgrasp.certificate`): a scenario whose box cannot
    be held at rest at an end of the path within fp_max returns ``infeasible`` at once, with
    the reason as its message, and no NLP is built or solved. IPOPT then runs within
    ``limits`` (:class:`jaxgrasp.limits.SolveLimits`); a solve that stops at a limit returns
    ``max_iterations`` / ``time_limit`` with its best iterate and that point's violation.

    ``built``: a :class:`CasadiOCP` from :func:`build_casadi_ocp` to reuse (it must have been
    built for the same variant, formulation, N, substeps and frozen scenario data: path,
    bases, seeds); without it one is built here. ``warm_start``: start from a previous
    solution of the same built problem instead of the deterministic initial guess.
    """
    _check_args(variant, formulation, N, substeps)
    cert = static_certificate(scn, built.eps if built is not None else eps)
    if cert.infeasible:
        nx = 18 if formulation == "full" else 6
        nan = float("nan")
        return CasadiSolution(
            status="infeasible", message=cert.reason, variant=variant, formulation=formulation,
            N=int(N), substeps=int(substeps), t_e=nan, objective=nan,
            x=np.full((int(N) + 1, nx), nan), u=np.full((int(N), 2), nan),
            lam_g=np.zeros(0), lam_x=np.zeros(0), iterations=0, solve_time_s=0.0,
            build_time_s=0.0, max_violation=nan, w=None, certificate=cert,
        )
    if built is None:
        built = build_casadi_ocp(scn, variant, formulation, N, substeps, eps)
        extra_build = 0.0
    else:
        want = (variant, formulation, int(N), int(substeps))
        have = (built.variant, built.formulation, built.N, built.substeps)
        if want != have:
            raise ValueError(f"built is for (variant, formulation, N, substeps) = {have}, "
                             f"asked for {want}")
        if built.key[-1] != _frozen_key(scn):
            raise ValueError(f"{scn.source}: built for another path, base placement or IK "
                             "seeds; build a new one with build_casadi_ocp")
        extra_build = 0.0
    n_before = len(built.solvers)
    warm = warm_start is not None
    solver, t_create = built.solver(print_level, limits, tol, warm=warm)
    best = built.callbacks[(int(print_level), limits, float(tol), bool(warm))]
    if len(built.solvers) > n_before:
        extra_build = t_create
    pnum = scenario_params(scn)
    q0 = None
    if formulation == "full":
        q0 = np.asarray(built.model.qpath(0.0, pnum)[0]).ravel()
    lbw, ubw, lbg, ubg = _bounds(built, scn, q0)
    if warm_start is not None:
        w0 = _pack_from_solution(built, warm_start)
        kw = dict(lam_g0=warm_start.lam_g, lam_x0=warm_start.lam_x)
    else:
        w0 = initial_guess(built, scn, pnum)
        kw = {}
    best.reset(lbw, ubw, lbg, ubg)
    t0 = time.perf_counter()
    res = solver(x0=w0, p=pnum, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, **kw)
    t_solve = time.perf_counter() - t0
    st = solver.stats()
    msg = str(st.get("return_status", "unknown"))
    status = _STATUS.get(msg, "failed")
    iters = int(st.get("iter_count", -1))
    w = np.asarray(res["x"]).ravel()
    viol = _violation(w, np.asarray(res["g"]).ravel(), lbw, ubw, lbg, ubg)
    obj = float(res["f"])
    if status in ("max_iterations", "time_limit"):
        if best.best is not None and (max(best.best[1], best.feas_tol), best.best[2]) < (
                max(viol, best.feas_tol), obj):
            _, viol, obj, w = best.best
        msg = (f"{msg}: stopped by the limit ({iters} iterations, {t_solve:.1f} s; limits "
               f"{limits.max_iterations} iterations, {limits.time_limit_s:g} s); best iterate's "
               f"largest violation {viol:.3g}")
    best.bounds = None
    te, x, u = _unpack_solution(built, w)
    return CasadiSolution(
        status=status, message=msg, variant=variant, formulation=formulation, N=int(N),
        substeps=int(substeps), t_e=te, objective=obj, x=x, u=u,
        lam_g=np.asarray(res["lam_g"]).ravel(), lam_x=np.asarray(res["lam_x"]).ravel(),
        iterations=iters, solve_time_s=t_solve,
        build_time_s=built.build_time_s + extra_build, max_violation=viol, w=w,
    )


def _pack_from_solution(ocp: CasadiOCP, sol: CasadiSolution) -> np.ndarray:
    """Decision vector of a previous solution (its raw ``w`` when it has the same layout)."""
    L, N = ocp.layout, ocp.N
    if sol.w is not None and sol.w.size == L["n_w"]:
        return np.array(sol.w, dtype=float)
    raise ValueError("warm_start: the solution comes from a problem of another layout")


# ---------------------------------------------------------------------------------------
# Benchmark (python -m jaxgrasp.casadi_ref [--out FILE] [--N 100] [--substeps 1,4] ...)
# ---------------------------------------------------------------------------------------


def benchmark(names=("3D1", "3D2", "6D1", "6D2"), variants=VARIANTS, formulations=FORMULATIONS,
              substeps=(1, 4), N: int = 100, verbose: bool = True) -> dict:
    """Build and solve every combination once; rows of status, t_e, objective, f_p,
    iterations, build and solve times (s), with the machine's load for context."""
    import os
    import platform
    from jaxgrasp.scenario import bundled_path, load_scenario

    rows = []
    for name in names:
        scn = load_scenario(bundled_path(name))
        for form in formulations:
            for M in substeps:
                for var in variants:
                    ocp = build_casadi_ocp(scn, var, form, N, M)
                    sol = solve_casadi(scn, var, form, N, M, built=ocp)
                    row = dict(
                        scenario=name, variant=var, formulation=form, N=N, substeps=M,
                        status=sol.status, message=sol.message, t_e=sol.t_e,
                        objective=sol.objective, fp0=float(sol.x[0, 1]),
                        fp_max=float(sol.x[:, 1].max()),
                        iterations=sol.iterations, solve_time_s=sol.solve_time_s,
                        build_time_s=sol.build_time_s, max_violation=sol.max_violation,
                        n_w=ocp.layout["n_w"], n_g=ocp.layout["n_g"],
                        load_avg_1min=os.getloadavg()[0],
                    )
                    rows.append(row)
                    if verbose:
                        print(f"{name} {var:5s} {form:7s} M={M} {sol.status:10s} "
                              f"t_e={sol.t_e:.4f} J={sol.objective:.3f} "
                              f"fp0={row['fp0']:.2f} it={sol.iterations:4d} "
                              f"solve={sol.solve_time_s:6.2f}s build={sol.build_time_s:5.2f}s",
                              flush=True)
    return dict(
        solver="casadi " + ca.__version__ + " / IPOPT (MUMPS), jaxgrasp.casadi_ref",
        machine=dict(platform=platform.platform(), cpu_count=os.cpu_count(),
                     processor=platform.processor()),
        tol=1e-8, eps=1e-3, rows=rows,
    )


def mu_sweep(scn, mus, variant: str = "const", formulation: str = "reduced", N: int = 100,
             substeps: int = 1, warm: bool = False) -> dict:
    """Solve for every mu in ``mus`` with one built NLP (cold starts from the deterministic
    guess, or ``warm``: each from the previous converged solution). Times in s."""
    t0 = time.perf_counter()
    ocp = build_casadi_ocp(scn, variant, formulation, N, substeps)
    t_build = time.perf_counter() - t0
    rows, prev = [], None
    t0 = time.perf_counter()
    for mu in mus:
        sol = solve_casadi(scn.replace(mu=float(mu)), variant, formulation, N, substeps,
                           built=ocp, warm_start=prev if warm else None)
        rows.append(dict(mu=float(mu), status=sol.status, t_e=sol.t_e,
                         objective=sol.objective, fp0=float(sol.x[0, 1]),
                         iterations=sol.iterations, solve_time_s=sol.solve_time_s))
        if sol.status == "converged":
            prev = sol
    total = time.perf_counter() - t0
    return dict(scenario=scn.name, variant=variant, formulation=formulation, N=N,
                substeps=substeps, warm=warm, build_time_s=t_build, total_time_s=total,
                n_converged=sum(r["status"] == "converged" for r in rows), rows=rows)


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="JSON file for the table")
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--substeps", default="1,4")
    ap.add_argument("--scenarios", default="3D1,3D2,6D1,6D2")
    ap.add_argument("--formulations", default="reduced,full")
    ap.add_argument("--variants", default="const,vary")
    ap.add_argument("--mu-sweep", default=None,
                    help="lo:hi:n, e.g. 0.3:0.8:64: also time a mu loop on the first scenario")
    a = ap.parse_args()
    res = benchmark(tuple(a.scenarios.split(",")), tuple(a.variants.split(",")),
                    tuple(a.formulations.split(",")),
                    tuple(int(m) for m in a.substeps.split(",")), a.N)
    if a.mu_sweep:
        from jaxgrasp.scenario import bundled_path, load_scenario

        lo, hi, n = a.mu_sweep.split(":")
        mus = np.linspace(float(lo), float(hi), int(n))
        scn0 = load_scenario(bundled_path(a.scenarios.split(",")[0]))
        res["mu_sweep"] = []
        for var in a.variants.split(","):
            for warm in (False, True):
                sw = mu_sweep(scn0, mus, var, "reduced", a.N, 1, warm=warm)
                print(f"mu sweep {var} warm={warm}: {sw['n_converged']}/{len(mus)} converged, "
                      f"{sw['total_time_s']:.2f} s total (build {sw['build_time_s']:.2f} s)",
                      flush=True)
                res["mu_sweep"].append(sw)
    if a.out:
        from jaxgrasp.outcome import json_safe

        with open(a.out, "w") as fh:       # a certified-infeasible row has no t_e: null, not NaN
            json.dump(json_safe(res), fh, indent=1, allow_nan=False)

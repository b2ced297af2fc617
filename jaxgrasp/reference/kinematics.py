"""The UR10e in CasADi: standard-DH forward kinematics, geometric Jacobian, closed-form
inverse kinematics (8 branches), and the flange poses and twists the grasp asks of each arm
(docs/model.md "Tool frames", "Joint velocities").

Written again from the DH table, sharing nothing with :mod:`jaxgrasp.model.kinematics`.
"""

from __future__ import annotations

import numpy as np

from jaxgrasp.runtime.extras import require
from jaxgrasp.reference.params import R_BL, R_L_TOOL, Params

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")

UR10E_A = np.array([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0])
"""m, standard-DH link lengths a_i of the UR10e."""
UR10E_D = np.array([0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655])
"""m, standard-DH offsets d_i."""
UR10E_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
"""rad, standard-DH twists alpha_i."""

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
    """Inverse of a homogeneous transform (4x4)."""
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

def wrap_to(q, centre):
    """centre + atan2(sin(q - centre), cos(q - centre)): q moved into (centre - pi, centre + pi]."""
    return centre + ca.atan2(ca.sin(q - centre), ca.cos(q - centre))

def _rpy_np(rpy) -> np.ndarray:
    """URDF R = Rz(yaw) Ry(pitch) Rx(roll) as a numpy array."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx

def base_np(scn, side: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, p): axes and origin of robot base ``side`` (0 left, 1 right) in F_0."""
    xyz = scn.left_base_xyz if side == 0 else scn.right_base_xyz
    rpy = scn.left_base_rpy if side == 0 else scn.right_base_rpy
    return _rpy_np(np.asarray(rpy, dtype=float)), np.asarray(xyz, dtype=float)

def contact_offsets_expr(prm: Params) -> tuple:
    """{r_BE_l}_l = [e_x, e_y, -a/2], {r_BE_r}_l = [e_x, e_y, +a/2] (eq. 16)."""
    half = 0.5 * prm.size_a
    return (ca.vertcat(prm.e_x, prm.e_y, -half), ca.vertcat(prm.e_x, prm.e_y, half))

def flange_world_expr(R, r, side: int, prm: Params) -> tuple:
    """(R_0f, p_f): flange axes and origin in F_0; p_f = E_j - pad_offset z_tool."""
    R0l = ca.mtimes(R, ca.DM(R_BL))
    r_l = contact_offsets_expr(prm)[side]
    E = r + ca.mtimes(R0l, r_l)
    R0f = ca.mtimes(R0l, ca.DM(R_L_TOOL[side]))
    return R0f, E - prm.pad_offset * R0f[:, 2]

def flange_base_expr(R, r, side: int, prm: Params, Rb: np.ndarray, pb: np.ndarray):
    """Flange pose (4x4) in base frame j."""
    R0f, pf = flange_world_expr(R, r, side, prm)
    RbT = ca.DM(Rb.T)
    return ca.vertcat(ca.horzcat(ca.mtimes(RbT, R0f), ca.mtimes(RbT, pf - ca.DM(pb))),
                      ca.horzcat(0, 0, 0, 1))

def twist_base_expr(R, r, r_dot, omega, side: int, prm: Params, Rb: np.ndarray):
    """xi_j = [velocity of the flange origin; omega] in base frame j (6,)."""
    _, pf = flange_world_expr(R, r, side, prm)
    v = r_dot + ca.cross(omega, pf - r)
    RbT = ca.DM(Rb.T)
    return ca.vertcat(ca.mtimes(RbT, v), ca.mtimes(RbT, omega))


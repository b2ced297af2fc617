"""UR10e kinematics: standard-DH forward kinematics, geometric Jacobian, closed-form IK.

Standard DH (docs/model.md): T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), frame 0 = robot base,
frame 6 = flange. Frame i moves with joint i, joint i turns about z_{i-1}.

All functions are pure JAX in float64 and accept any leading batch shape ``*b``. Each also
takes a keyword ``xp`` (array module, default ``jax.numpy``); ``xp=numpy`` runs the same
code eagerly in NumPy, for host-side checks that should not pay a compilation
(:func:`jaxgrasp.model.arms.resolve_ik`).

Inverse kinematics (:func:`inverse_kinematics`) returns all 8 closed-form branches in a
fixed order. Branch index ``k`` (0..7) encodes three signs:

- bit 0 (``k & 1``): shoulder, sigma_1 = +1 if clear else -1,
  q1 = atan2(p5y, p5x) + sigma_1 acos(d4 / rho) + pi/2;
- bit 1 (``k & 2``): wrist, sigma_5 = +1 if clear else -1, q5 = sigma_5 acos(c5);
- bit 2 (``k & 4``): elbow, sigma_3 = +1 if clear else -1, q3 = sigma_3 acos(c3);

where p5 = flange origin - d6 z_6 is the origin of frame 5, rho = |p5_xy|, c5 = z_6 . z_1
and c3 is the cosine of the elbow angle from the planar 2R sub-chain. Angles are wrapped
to (-pi, pi]. Whether an elbow sign is "elbow up" depends on the shoulder sign and on the
pose (see :func:`elbow_up`).

Every inverse-trigonometric argument is guarded with the double-``where`` trick, so the
values and the derivatives (``jax.jacfwd`` w.r.t. the target pose) are finite for every
input, including unreachable poses and the wrist singularity (sin q5 = 0), where the
branch is flagged invalid instead.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxgrasp.model.frames import bmm

XArray = Array | np.ndarray
"""An array of the module ``xp`` a function runs in (jax.numpy by default, or numpy)."""

UR10E_A = (0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0)
"""m, DH link lengths a_i (UR10e, Universal Robots' published table)."""
UR10E_D = (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655)
"""m, DH link offsets d_i."""
UR10E_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
"""rad, DH link twists alpha_i."""

# cos/sin of the twists, exact (0, +-1) rather than cos(pi/2) = 6e-17.
_CA = tuple(float(np.round(np.cos(x))) for x in UR10E_ALPHA)
_SA = tuple(float(np.round(np.sin(x))) for x in UR10E_ALPHA)

N_BRANCHES = 8
"""Number of closed-form IK branches."""

SINGULAR_EPS = 1e-6
"""A branch is invalid where |sin q5|, |sin q3| or sqrt(1 - (d4/rho)^2) is below this."""


# ---------------------------------------------------------------------------------------
# Small NaN-safe helpers
# ---------------------------------------------------------------------------------------

def wrap_angle(x: Float[ArrayLike, "*b"], *, xp=jnp) -> Float[XArray, "*b"]:
    """Angle wrapped to (-pi, pi] (derivative 1 almost everywhere)."""
    x = xp.asarray(x, dtype=xp.float64)
    return xp.pi - xp.mod(xp.pi - x, 2.0 * xp.pi)


def _safe_acos(x: XArray, xp) -> tuple[XArray, XArray]:
    """acos(x) with ok = |x| < 1; outside, acos(clip(x)) with zero (not NaN) derivative."""
    ok = xp.abs(x) < 1.0
    xs = xp.where(ok, x, 0.0)
    y = xp.where(ok, xp.arccos(xs), xp.where(x > 0, 0.0, xp.pi))
    return y, ok


def _safe_atan2(y: XArray, x: XArray, xp) -> XArray:
    """atan2 with finite derivatives at (0, 0) (value 0 there)."""
    zero = (xp.abs(x) + xp.abs(y)) == 0.0
    return xp.arctan2(xp.where(zero, 0.0, y), xp.where(zero, 1.0, x))


def _safe_sqrt(x: XArray, xp) -> XArray:
    """sqrt(max(x, 0)) with finite derivative at 0."""
    pos = x > 0.0
    return xp.where(pos, xp.sqrt(xp.where(pos, x, 1.0)), 0.0)


# ---------------------------------------------------------------------------------------
# Forward kinematics and Jacobian
# ---------------------------------------------------------------------------------------

def dh_transform(
    q: Float[ArrayLike, "*b"], a: float, d: float, ca: float, sa: float, *, xp=jnp
) -> Float[XArray, "*b 4 4"]:
    """Rz(q) Tz(d) Tx(a) Rx(alpha) with ca = cos(alpha), sa = sin(alpha)."""
    q = xp.asarray(q, dtype=xp.float64)
    c, s = xp.cos(q), xp.sin(q)
    o, i = xp.zeros_like(q), xp.ones_like(q)
    return xp.stack(
        [
            xp.stack([c, -s * ca, s * sa, a * c], -1),
            xp.stack([s, c * ca, -c * sa, a * s], -1),
            xp.stack([o, sa * i, ca * i, d * i], -1),
            xp.stack([o, o, o, i], -1),
        ],
        -2,
    )


def _link_transforms(q: XArray, xp) -> list[XArray]:
    return [dh_transform(q[..., i], UR10E_A[i], UR10E_D[i], _CA[i], _SA[i], xp=xp)
            for i in range(6)]


def link_frames(q: Float[ArrayLike, "*b 6"], *, xp=jnp) -> Float[XArray, "*b 7 4 4"]:
    """Poses of DH frames 0..6 in the base frame (frame 0 = identity, 6 = flange)."""
    q = xp.asarray(q, dtype=xp.float64)
    assert q.shape[-1] == 6, f"q must end in 6 joints, got shape {q.shape}"
    T = xp.broadcast_to(xp.eye(4), q.shape[:-1] + (4, 4))
    frames = [T]
    for Ti in _link_transforms(q, xp):
        T = bmm(T, Ti)
        frames.append(T)
    return xp.stack(frames, -3)


def forward_kinematics(q: Float[ArrayLike, "*b 6"], *, xp=jnp) -> Float[XArray, "*b 4 4"]:
    """Flange pose T_06(q) in the base frame (4x4, m)."""
    q = xp.asarray(q, dtype=xp.float64)
    assert q.shape[-1] == 6, f"q must end in 6 joints, got shape {q.shape}"
    T = xp.broadcast_to(xp.eye(4), q.shape[:-1] + (4, 4))
    for Ti in _link_transforms(q, xp):
        T = bmm(T, Ti)
    return T


def jacobian(q: Float[ArrayLike, "*b 6"], *, xp=jnp) -> Float[XArray, "*b 6 6"]:
    """Geometric Jacobian J(q) in the base frame: [v; omega] = J q_dot (eq. 30b-c, 34).

    Rows 0-2: linear velocity of the flange origin (m/rad); rows 3-5: angular velocity.
    Column i: [z_{i} x (p_6 - p_{i}); z_{i}] with z_i, p_i the axis and origin of frame i,
    i = 0..5 (joint i+1 turns about z_i).
    """
    F = link_frames(q, xp=xp)
    z = F[..., :6, :3, 2]
    p = F[..., :6, :3, 3]
    p6 = F[..., 6, None, :3, 3]
    Jv = xp.cross(z, p6 - p)
    return xp.swapaxes(xp.concatenate([Jv, z], -1), -1, -2)


def sigma_min(J: Float[ArrayLike, "*b m n"], *, xp=jnp) -> Float[XArray, "*b"]:
    """Smallest singular value of J (m/rad for the geometric Jacobian's mixed rows)."""
    return xp.linalg.svd(xp.asarray(J, dtype=xp.float64), compute_uv=False)[..., -1]


def manipulability(J: Float[ArrayLike, "*b 6 6"], *, xp=jnp) -> Float[XArray, "*b"]:
    """Yoshikawa manipulability sqrt(det(J J^T)) = |det J| for the square Jacobian."""
    return xp.abs(xp.linalg.det(xp.asarray(J, dtype=xp.float64)))


# ---------------------------------------------------------------------------------------
# Inverse kinematics
# ---------------------------------------------------------------------------------------

def branch_signs(k: int) -> tuple[int, int, int]:
    """(sigma_1 shoulder, sigma_5 wrist, sigma_3 elbow) of branch k (see module docstring)."""
    return (1 - 2 * (k & 1), 1 - 2 * ((k >> 1) & 1), 1 - 2 * ((k >> 2) & 1))


_SIG1 = np.array([branch_signs(k)[0] for k in range(N_BRANCHES)], dtype=np.float64)
_SIG5 = np.array([branch_signs(k)[1] for k in range(N_BRANCHES)], dtype=np.float64)
_SIG3 = np.array([branch_signs(k)[2] for k in range(N_BRANCHES)], dtype=np.float64)


def _inv_transform(T: XArray, xp) -> XArray:
    R, p = T[..., :3, :3], T[..., :3, 3]
    Rt = xp.swapaxes(R, -1, -2)
    top = xp.concatenate([Rt, -bmm(Rt, p[..., None])], -1)
    bottom = xp.broadcast_to(xp.array([0.0, 0.0, 0.0, 1.0]), top.shape[:-2] + (1, 4))
    return xp.concatenate([top, bottom], -2)


def inverse_kinematics_diagnostics(
    T: Float[ArrayLike, "*b 4 4"], *, xp=jnp
) -> tuple[Float[XArray, "*b 8 6"], Bool[XArray, "*b 8"], dict[str, Float[XArray, "*b 8"]]]:
    """:func:`inverse_kinematics` plus the reach indicators of :func:`ik_indicators`."""
    return _ik(xp.asarray(T, dtype=xp.float64), xp)


def ik_indicators(T: Float[ArrayLike, "*b 4 4"], *, xp=jnp) -> dict[str, XArray]:
    """Reach and singularity indicators of the 8 branches (for diagnostics).

    Returns a dict of (*b, 8) arrays: ``shoulder`` = (d4/rho)^2 - 1 (< 0 reachable; the
    shoulder singularity is at 0: frame-5 origin in the plane of z_0 and z_1), ``wrist`` =
    c5^2 - 1 (< 0 reachable; wrist singularity sin q5 = 0 at 0), ``elbow`` = c3^2 - 1
    (< 0 reachable; elbow stretched or folded at 0). Invalid shoulder branches give
    meaningless wrist and elbow entries.
    """
    return _ik(xp.asarray(T, dtype=xp.float64), xp)[2]


def inverse_kinematics(
    T: Float[ArrayLike, "*b 4 4"], *, xp=jnp
) -> tuple[Float[XArray, "*b 8 6"], Bool[XArray, "*b 8"]]:
    """All 8 closed-form IK solutions of the UR10e flange pose T (base frame).

    Returns ``q`` (*b, 8, 6) rad in (-pi, pi] in the branch order of the module docstring,
    and ``valid`` (*b, 8): the branch exists and is not singular (shoulder, wrist and elbow
    indicators at least ``SINGULAR_EPS`` away from the degenerate value). Invalid branches
    carry finite placeholder angles. Values and derivatives are NaN-free everywhere.
    """
    q, valid, _ = _ik(xp.asarray(T, dtype=xp.float64), xp)
    return q, valid


def inverse_kinematics_branch(
    T: Float[ArrayLike, "*b 4 4"], branch: ArrayLike, *, xp=jnp
) -> Float[XArray, "*b 6"]:
    """The one IK solution of branch ``branch`` (int, broadcastable to the batch; may be
    traced) — the same closed form as :func:`inverse_kinematics` at an eighth of the cost."""
    T = xp.asarray(T, dtype=xp.float64)
    k = xp.asarray(branch)[..., None]
    sig = (xp.asarray(_SIG1)[k], xp.asarray(_SIG5)[k], xp.asarray(_SIG3)[k])
    return _ik(T, xp, sig)[0][..., 0, :]


def _ik(T: XArray, xp, sig=None) -> tuple[XArray, XArray, dict[str, XArray]]:
    assert T.shape[-2:] == (4, 4), f"T must end in (4, 4), got shape {T.shape}"
    # branch signs of q1, q5, q3: all 8 branches, or the given ones
    sig1, sig5, sig3 = (_SIG1, _SIG5, _SIG3) if sig is None else sig
    a2, a3 = UR10E_A[1], UR10E_A[2]
    d1, d4, d5, d6 = UR10E_D[0], UR10E_D[3], UR10E_D[4], UR10E_D[5]
    T8 = T[..., None, :, :]                                   # (*b, 1, 4, 4)
    x6, y6, z6, p6 = T8[..., :3, 0], T8[..., :3, 1], T8[..., :3, 2], T8[..., :3, 3]

    # q1: frame-5 origin p5 satisfies p5 . z_1 = d4 with z_1 = [sin q1, -cos q1, 0].
    p5 = p6 - d6 * z6
    rho2 = p5[..., 0] ** 2 + p5[..., 1] ** 2
    rho = _safe_sqrt(rho2, xp)
    ratio = xp.where(rho > d4 * 1e-12, d4 / xp.where(rho > d4 * 1e-12, rho, 1.0), 2.0)
    acos1, ok1 = _safe_acos(ratio, xp)
    q1 = _safe_atan2(p5[..., 1], p5[..., 0], xp) + sig1 * acos1 + 0.5 * xp.pi
    s1, c1 = xp.sin(q1), xp.cos(q1)

    # q5: c5 = z_6 . z_1 = (p6 . z_1 - d4) / d6.
    c5 = (p6[..., 0] * s1 - p6[..., 1] * c1 - d4) / d6
    acos5, ok5 = _safe_acos(c5, xp)
    q5 = sig5 * acos5
    # q6: z_1 in frame 6 is [s5 c6, -s5 s6, c5]; sign(s5) = sigma_5.
    xz = x6[..., 0] * s1 - x6[..., 1] * c1
    yz = y6[..., 0] * s1 - y6[..., 1] * c1
    q6 = _safe_atan2(-sig5 * yz, sig5 * xz, xp)

    # T14 = T01^-1 T T56^-1 T45^-1; its origin gives the planar 2R problem for q2, q3.
    T01 = dh_transform(q1, UR10E_A[0], d1, _CA[0], _SA[0], xp=xp)
    T45 = dh_transform(q5, UR10E_A[4], d5, _CA[4], _SA[4], xp=xp)
    T56 = dh_transform(q6, UR10E_A[5], d6, _CA[5], _SA[5], xp=xp)
    T14 = bmm(bmm(bmm(_inv_transform(T01, xp), T8), _inv_transform(T56, xp)), _inv_transform(T45, xp))
    px, py = T14[..., 0, 3], T14[..., 1, 3]
    c3 = (px**2 + py**2 - a2**2 - a3**2) / (2.0 * a2 * a3)
    acos3, ok3 = _safe_acos(c3, xp)
    q3 = sig3 * acos3
    q2 = _safe_atan2(py, px, xp) - _safe_atan2(a3 * xp.sin(q3), a2 + a3 * xp.cos(q3), xp)
    q234 = _safe_atan2(T14[..., 1, 0], T14[..., 0, 0], xp)
    q4 = q234 - q2 - q3

    q = wrap_angle(xp.stack([q1, q2, q3, q4, q5, q6], -1), xp=xp)
    shape = q.shape[:-1]
    ind = {"shoulder": xp.broadcast_to(ratio**2 - 1.0, shape),
           "wrist": xp.broadcast_to(c5**2 - 1.0, shape),
           "elbow": xp.broadcast_to(c3**2 - 1.0, shape)}
    eps2 = SINGULAR_EPS**2
    valid = (
        ok1 & ok5 & ok3
        & (-ind["shoulder"] > eps2) & (-ind["wrist"] > eps2) & (-ind["elbow"] > eps2)
    )
    return q, valid, ind


def elbow_up(q: Float[ArrayLike, "*#b 6"], R_base: Float[ArrayLike, "*#b 3 3"] | None = None,
             *, xp=jnp) -> Bool[XArray, "*#b"]:
    """Whether the elbow (origin of frame 2) lies above the shoulder-wrist line.

    "Above" is along the world z axis: the elbow's offset from the line through the
    shoulder (origin of frame 1) and the wrist (origin of frame 3), projected on world z,
    is positive. ``R_base`` (3, 3) rotates base-frame vectors into F_0 (identity if None).
    """
    F = link_frames(q, xp=xp)
    S, E, W = F[..., 1, :3, 3], F[..., 2, :3, 3], F[..., 3, :3, 3]
    u = W - S
    u = u / xp.linalg.norm(u, axis=-1, keepdims=True)
    n = (E - S) - xp.sum((E - S) * u, -1, keepdims=True) * u
    up = xp.array([0.0, 0.0, 1.0])
    if R_base is not None:
        up = xp.swapaxes(xp.asarray(R_base, dtype=xp.float64), -1, -2) @ up
    return xp.sum(n * up, -1) > 0.0


__all__ = [
    "UR10E_A",
    "UR10E_D",
    "UR10E_ALPHA",
    "N_BRANCHES",
    "SINGULAR_EPS",
    "wrap_angle",
    "dh_transform",
    "link_frames",
    "forward_kinematics",
    "jacobian",
    "sigma_min",
    "manipulability",
    "branch_signs",
    "inverse_kinematics",
    "inverse_kinematics_branch",
    "ik_indicators",
    "inverse_kinematics_diagnostics",
    "elbow_up",
]

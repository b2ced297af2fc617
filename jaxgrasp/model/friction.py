"""No-slip constraints of the two pads (eqs. 12, 15, 24-25 corrected in docs/model.md).

Every constraint is written as ``g <= 0`` and measured in newtons of normal force, with
mu* = safety * mu and c = (2/3) mu* R (``scn.torsion_coeff``):

=====================  ==========================================  =================
name                   g                                           from
=====================  ==========================================  =================
normal_left            -f_lN                                       (12a)
normal_right           f_rN                                        (12b)
cone_left              sqrt(f_lTx^2 + f_lTy^2 + eps^2)/mu* - f_lN  (12c), (24c)
cone_right             sqrt(f_rTx^2 + f_rTy^2 + eps^2)/mu* + f_rN  (12c), (24d)
torsion_left_pos       t_lN/c - f_lN                               (15), (25a)
torsion_left_neg       -t_lN/c - f_lN                              (15), (25a)
torsion_right_pos      t_rN/c + f_rN                               (15), (25b)
torsion_right_neg      -t_rN/c + f_rN                              (15), (25b)
fp_min                 fp_min - f_p                                (29f)
fp_max                 f_p - fp_max                                (29f)
=====================  ==========================================  =================

Eq. (25) of the paper bounds f_N^2 where it must bound the contact torque t_N^2 (eq. 15);
the torsion rows use t_N. The cone and torsion rows are the linear (SOC / polyhedral) forms
of (24c-d) and (25), which are better conditioned than the squared ones.

**eps smoothing.** ``sqrt(|f_T|^2 + eps^2)`` replaces ``|f_T|`` so that the cone rows stay
C-infinity with finite gradients at zero tangential force (e.g. the box at rest lying
flat). It over-estimates |f_T| by at most ``eps``, so the smoothed cone is conservative by
at most ``eps / mu*`` newtons of normal force (about 2 mN for eps = 1e-3, mu* = 0.48).
``eps = 0`` gives the exact cone with a NaN-safe (zero) gradient at f_T = 0.

Each of the first eight rows is affine in f_p with slope -1 (f_T and t_N do not depend on
f_p, since f_p z_l has no tangential part and r_BE x z_l has no z_l component), which
:func:`required_fp` exploits.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model.grasp import ContactWrenches, contact_wrenches
from jaxgrasp.model.path import ObjectMotion, PathGeometry, motion_from_geometry, object_motion

NO_SLIP_NAMES: tuple[str, ...] = (
    "normal_left",
    "normal_right",
    "cone_left",
    "cone_right",
    "torsion_left_pos",
    "torsion_left_neg",
    "torsion_right_pos",
    "torsion_right_neg",
    "fp_min",
    "fp_max",
)
"""Names of the rows of :func:`no_slip_constraints`, in order."""

N_SLIP = 8
"""The first N_SLIP rows are the contact (no-slip) rows; the last two are the f_p bounds."""


def _safe_norm2(x: Array, y: Array) -> Array:
    """sqrt(x^2 + y^2) with a zero (not NaN) gradient at the origin (double-where)."""
    sq = x**2 + y**2
    pos = sq > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _tangential(x: Array, y: Array, eps: float) -> Array:
    if isinstance(eps, (int, float)) and eps == 0:
        return _safe_norm2(x, y)
    return jnp.sqrt(x**2 + y**2 + eps**2)


def no_slip_from_wrenches(
    scn, cw: ContactWrenches, f_p: Float[ArrayLike, "*#b"], eps: float = 1e-3
) -> Float[Array, "*#b 10"]:
    """The ten rows of :data:`NO_SLIP_NAMES` (N, <= 0 when satisfied) from pad wrenches."""
    return no_slip_from_local(scn, _local_components(cw), f_p, eps)


def _local_components(cw: ContactWrenches) -> Float[Array, "*#b 8"]:
    """The components of :data:`LOCAL_NAMES` of the pad wrenches."""
    return jnp.concatenate([cw.f_l_local, cw.f_r_local, cw.t_l_local[..., 2:], cw.t_r_local[..., 2:]], -1)


LOCAL_NAMES: tuple[str, ...] = ("f_lTx", "f_lTy", "f_lN", "f_rTx", "f_rTy", "f_rN", "t_lN", "t_rN")
"""The pad wrench components the no-slip rows read (N, N m; in F_l), in the order of
:func:`no_slip_from_local` and :func:`local_coefficients`."""


def no_slip_from_local(
    scn, local: Float[Array, "*#b 8"], f_p: Float[ArrayLike, "*#b"], eps: float = 1e-3
) -> Float[Array, "*#b 10"]:
    """The ten no-slip rows from the pad wrench components of :data:`LOCAL_NAMES`."""
    f_p = jnp.asarray(f_p, dtype=jnp.float64)
    mu = scn.mu_star
    c = scn.torsion_coeff
    fl, fr = local[..., 0:3], local[..., 3:6]
    tlN, trN = local[..., 6], local[..., 7]
    flN, frN = fl[..., 2], fr[..., 2]
    fp = jnp.broadcast_to(f_p, flN.shape)
    rows = [
        -flN,
        frN,
        _tangential(fl[..., 0], fl[..., 1], eps) / mu - flN,
        _tangential(fr[..., 0], fr[..., 1], eps) / mu + frN,
        tlN / c - flN,
        -tlN / c - flN,
        trN / c + frN,
        -trN / c + frN,
        scn.fp_min - fp,
        fp - scn.fp_max,
    ]
    return jnp.stack(rows, -1)


def no_slip_from_motion(
    scn, motion: ObjectMotion, f_p: Float[ArrayLike, "*#b"], eps: float = 1e-3
) -> Float[Array, "*#b 10"]:
    """No-slip rows (N, <= 0 when satisfied) for an :class:`ObjectMotion` and prestress f_p."""
    return no_slip_from_wrenches(scn, contact_wrenches(scn, motion, f_p), f_p, eps)


def no_slip_constraints(
    scn,
    s: Float[ArrayLike, "*#b"],
    s_dot: Float[ArrayLike, "*#b"],
    s_ddot: Float[ArrayLike, "*#b"],
    f_p: Float[ArrayLike, "*#b"],
    eps: float = 1e-3,
) -> Float[Array, "*#b 10"]:
    """No-slip rows (N, <= 0 when satisfied) at path parameter s, with s_dot (1/s),
    s_ddot (1/s^2) and prestress f_p (N); see the module docstring for the rows."""
    return no_slip_from_motion(scn, object_motion(scn, s, s_dot, s_ddot), f_p, eps)


def local_coefficients(scn, geo: PathGeometry) -> Float[Array, "*#b 8 4"]:
    """Coefficients of the pad wrench components (:data:`LOCAL_NAMES`) in the basis
    [s_dot^2, s_ddot, 1, f_p] at the path geometry ``geo``: the components are exactly
    linear in these (eqs. 1, 10, 19-21: r_ddot = r'' s_dot^2 + r' s_ddot,
    omega_dot = w2 s_dot^2 + w1 s_ddot, omega x Theta omega = s_dot^2 w1 x Theta w1), so
    each column is the model's own wrench at one basis point minus the one at rest."""
    b = geo.r.shape[:-1]

    def local(sd, sdd, fp):
        mo = motion_from_geometry(geo, jnp.full(b, sd), jnp.full(b, sdd))
        return _local_components(contact_wrenches(scn, mo, jnp.full(b, fp)))

    w0 = local(0.0, 0.0, 0.0)
    cols = [local(1.0, 0.0, 0.0) - w0, local(0.0, 1.0, 0.0) - w0, w0, local(0.0, 0.0, 1.0) - w0]
    return jnp.stack(cols, -1)


def required_fp_from_motion(scn, motion: ObjectMotion, eps: float = 1e-3) -> Float[Array, "*#b"]:
    """Smallest f_p (N) meeting the eight contact rows (not the f_p bounds) for ``motion``.

    Each row is g_i(f_p) = g_i(0) - f_p, so the answer is max_i g_i(0).
    """
    g0 = no_slip_from_motion(scn, motion, jnp.zeros(motion.r.shape[:-1]), eps)
    return jnp.max(g0[..., :N_SLIP], axis=-1)


def required_fp(
    scn,
    s: Float[ArrayLike, "*#b"],
    s_dot: Float[ArrayLike, "*#b"],
    s_ddot: Float[ArrayLike, "*#b"],
    eps: float = 1e-3,
) -> Float[Array, "*#b"]:
    """Smallest prestress f_p (N) that satisfies every no-slip row except the f_p bounds.

    At rest and upright it is m g / (2 mu*) (plus at most eps/mu*, and more if the COM
    offset e_y makes the torsion rows bind).
    """
    return required_fp_from_motion(scn, object_motion(scn, s, s_dot, s_ddot), eps)


def contact_report(
    scn,
    s: Float[ArrayLike, "*#b"],
    s_dot: Float[ArrayLike, "*#b"],
    s_ddot: Float[ArrayLike, "*#b"],
    f_p: Float[ArrayLike, "*#b"],
) -> dict[str, Float[Array, "*#b"]]:
    """Per-pad force levels for plots (paper Figs. 10-11), all in N.

    Keys ``f_N_{left,right}`` = |f_N|, ``f_T_over_mu_{left,right}`` = |f_T| / mu*,
    ``t_N_over_c_{left,right}`` = |t_N| / c. No slip iff both ratios are <= |f_N| (and the
    normal forces push). Exact norms (no eps).
    """
    cw = contact_wrenches(scn, object_motion(scn, s, s_dot, s_ddot), f_p)
    mu, c = scn.mu_star, scn.torsion_coeff
    out = {}
    for side, f, t in (("left", cw.f_l_local, cw.t_l_local), ("right", cw.f_r_local, cw.t_r_local)):
        out[f"f_N_{side}"] = jnp.abs(f[..., 2])
        out[f"f_T_over_mu_{side}"] = _safe_norm2(f[..., 0], f[..., 1]) / mu
        out[f"t_N_over_c_{side}"] = jnp.abs(t[..., 2]) / c
    return out

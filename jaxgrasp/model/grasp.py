"""Grasp statics: the net wrench on the box and its split between the two pads (eqs. 1-11).

Conventions (docs/model.md): F_0 has g = [0, 0, -GRAVITY]; the contact frame F_l is fixed to the
box with axes ``R_BL`` in F_b (z_l = +x_b), so its rotation in F_0 is ``R @ R_BL``. The
prestress is {f_p}_l = [0, 0, f_p] with t_p = 0 (eq. 10), and

    f_l = f_b/2 + f_p z_l,   f_r = f_b/2 - f_p z_l,
    t_l = t_b/2 - r_BEl x f_l,   t_r = t_b/2 - r_BEr x f_r.

Eq. (11) of the paper writes +g where eq. (10) has -g; eq. (10) (f_b = m (r_ddot - g)) is
used here.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model.frames import R_BL, contact_offsets, skew
from jaxgrasp.model.path import ObjectMotion
from jaxgrasp.model.scenario import GRAVITY


def _mv(M: Float[Array, "*#b 3 3"], v: Float[Array, "*#b 3"]) -> Float[Array, "*#b 3"]:
    return jnp.einsum("...ij,...j->...i", M, v)


def _mtv(M: Float[Array, "*#b 3 3"], v: Float[Array, "*#b 3"]) -> Float[Array, "*#b 3"]:
    return jnp.einsum("...ji,...j->...i", M, v)


def _block(rows: list[list[jax.Array]]) -> jax.Array:
    """Block matrix from 3x3 blocks with common leading batch dims."""
    return jnp.concatenate([jnp.concatenate(row, axis=-1) for row in rows], axis=-2)


# ---------------------------------------------------------------------------------------
# Net wrench (eq. 1)
# ---------------------------------------------------------------------------------------


def inertia_body(scn) -> Float[Array, "3 3"]:
    """Theta_b = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2), kg m^2, uniform box in F_b."""
    a, b, c = scn.size[..., 0], scn.size[..., 1], scn.size[..., 2]
    diag = jnp.stack([b**2 + c**2, a**2 + c**2, a**2 + b**2], -1)
    return (scn.mass / 12.0)[..., None, None] * (diag[..., None, :] * jnp.eye(3))


def inertia_world(scn, R: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3 3"]:
    """Theta = R Theta_b R^T, kg m^2, inertia about the COM in F_0."""
    return R @ inertia_body(scn) @ jnp.swapaxes(R, -1, -2)


def net_wrench(scn, motion: ObjectMotion) -> tuple[Float[Array, "*b 3"], Float[Array, "*b 3"]]:
    """Net wrench h_b = (f_b N, t_b N m) in F_0 that realises ``motion`` (eq. 1).

    f_b = m (r_ddot - g), g = [0, 0, -GRAVITY]; t_b = Theta omega_dot + omega x Theta omega.
    """
    g = jnp.array([0.0, 0.0, -GRAVITY])
    f_b = scn.mass * (motion.r_ddot - g)
    Th = inertia_world(scn, motion.R)
    t_b = _mv(Th, motion.omega_dot) + jnp.cross(motion.omega, _mv(Th, motion.omega))
    return f_b, t_b


# ---------------------------------------------------------------------------------------
# Grasp matrix and its complements (eqs. 4, 7, 8, 9); vectors in any common frame
# ---------------------------------------------------------------------------------------


def grasp_matrix(
    r_BEl: Float[ArrayLike, "*b 3"], r_BEr: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 6 12"]:
    """W of eq. (4): W [f_l; t_l; f_r; t_r] = [f_b; t_b]."""
    Sl, Sr = skew(jnp.asarray(r_BEl)), skew(jnp.asarray(r_BEr))
    I = jnp.broadcast_to(jnp.eye(3), Sl.shape)
    O = jnp.zeros_like(Sl)
    return _block([[I, O, I, O], [Sl, I, Sr, I]])


def grasp_pinv(
    r_BEl: Float[ArrayLike, "*b 3"], r_BEr: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 12 6"]:
    """W^dagger of eq. (7) (weighting G of eq. 6): equal split of h_b between the pads."""
    Sl, Sr = skew(jnp.asarray(r_BEl)), skew(jnp.asarray(r_BEr))
    H = jnp.broadcast_to(0.5 * jnp.eye(3), Sl.shape)
    O = jnp.zeros_like(Sl)
    return _block([[H, O], [-0.5 * Sl, H], [H, O], [-0.5 * Sr, H]])


def internal_basis(
    r_BEl: Float[ArrayLike, "*b 3"], r_BEr: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 12 6"]:
    """V of eq. (8): W V = 0, h_{l,r} = W^dagger h_b + V h_p (eq. 5)."""
    Sl, Sr = skew(jnp.asarray(r_BEl)), skew(jnp.asarray(r_BEr))
    I = jnp.broadcast_to(jnp.eye(3), Sl.shape)
    O = jnp.zeros_like(Sl)
    return _block([[I, O], [-Sl, I], [-I, O], [Sr, -I]])


def internal_pinv(
    r_BEl: Float[ArrayLike, "*b 3"], r_BEr: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 6 12"]:
    """V^dagger of eq. (9): V^dagger V = I, h_p = V^dagger h_{l,r}."""
    Sl, Sr = skew(jnp.asarray(r_BEl)), skew(jnp.asarray(r_BEr))
    I = jnp.broadcast_to(jnp.eye(3), Sl.shape)
    O = jnp.zeros_like(Sl)
    return 0.5 * _block([[I, O, -I, O], [Sl, I, -Sr, -I]])


# ---------------------------------------------------------------------------------------
# Contact wrenches (eq. 10)
# ---------------------------------------------------------------------------------------


def contact_frame(
    scn, R: Float[Array, "*b 3 3"]
) -> tuple[Float[Array, "*b 3 3"], Float[Array, "*b 3"], Float[Array, "*b 3"]]:
    """(R_0l, r_BEl, r_BEr): F_l axes in F_0 (= R R_BL) and the contact offsets in F_0 (m)."""
    R0l = R @ R_BL
    rl_l, rr_l = contact_offsets(scn)
    return R0l, _mv(R0l, rl_l), _mv(R0l, rr_l)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ContactWrenches:
    """Wrenches exerted by the pads on the box (eq. 10), in F_0 and projected on F_l."""

    f_l: Float[Array, "*b 3"]
    """N, left pad force in F_0."""
    t_l: Float[Array, "*b 3"]
    """N m, left pad torque (about E_l) in F_0."""
    f_r: Float[Array, "*b 3"]
    """N, right pad force in F_0."""
    t_r: Float[Array, "*b 3"]
    """N m, right pad torque (about E_r) in F_0."""
    f_l_local: Float[Array, "*b 3"]
    """N, {f_l}_l = [f_lTx, f_lTy, f_lN] (eq. 11a)."""
    t_l_local: Float[Array, "*b 3"]
    """N m, {t_l}_l; z is the contact torque t_lN."""
    f_r_local: Float[Array, "*b 3"]
    """N, {f_r}_l = [f_rTx, f_rTy, f_rN] (eq. 11b), f_rN <= 0 when pushing."""
    t_r_local: Float[Array, "*b 3"]
    """N m, {t_r}_l; z is t_rN."""


def _package(R0l, f_l, t_l, f_r, t_r) -> ContactWrenches:
    return ContactWrenches(
        f_l=f_l, t_l=t_l, f_r=f_r, t_r=t_r,
        f_l_local=_mtv(R0l, f_l), t_l_local=_mtv(R0l, t_l),
        f_r_local=_mtv(R0l, f_r), t_r_local=_mtv(R0l, t_r),
    )


def contact_wrenches(scn, motion: ObjectMotion, f_p: Float[ArrayLike, "*b"]) -> ContactWrenches:
    """Pad wrenches for the prestress f_p (N) along z_l, closed form of eq. (10), t_p = 0.

    f_l = f_b/2 + f_p z_l, f_r = f_b/2 - f_p z_l, t_l = t_b/2 - r_BEl x f_l,
    t_r = t_b/2 - r_BEr x f_r, with r_BE = R R_BL {r_BE}_l (eq. 16).
    """
    f_b, t_b = net_wrench(scn, motion)
    R0l, r_l, r_r = contact_frame(scn, motion.R)
    fpz = jnp.asarray(f_p, dtype=jnp.float64)[..., None] * R0l[..., :, 2]
    f_l = 0.5 * f_b + fpz
    f_r = 0.5 * f_b - fpz
    t_l = 0.5 * t_b - jnp.cross(r_l, f_l)
    t_r = 0.5 * t_b - jnp.cross(r_r, f_r)
    return _package(R0l, f_l, t_l, f_r, t_r)


def contact_wrenches_pinv(
    scn, motion: ObjectMotion, f_p: Float[ArrayLike, "*b"]
) -> ContactWrenches:
    """Same split as :func:`contact_wrenches`, by h_{l,r} = W^dagger h_b + V h_p (eq. 5).

    h_p = [f_p z_l; 0] in F_0. Slower (12x6 products); a reference for the closed form.
    """
    f_b, t_b = net_wrench(scn, motion)
    R0l, r_l, r_r = contact_frame(scn, motion.R)
    fpz = jnp.asarray(f_p, dtype=jnp.float64)[..., None] * R0l[..., :, 2]
    h_b = jnp.concatenate([f_b, t_b], -1)
    h_p = jnp.concatenate([fpz, jnp.zeros_like(fpz)], -1)
    h = jnp.einsum("...ij,...j->...i", grasp_pinv(r_l, r_r), h_b) + jnp.einsum(
        "...ij,...j->...i", internal_basis(r_l, r_r), h_p
    )
    return _package(R0l, h[..., 0:3], h[..., 3:6], h[..., 6:9], h[..., 9:12])


def stacked(cw: ContactWrenches) -> Float[Array, "*b 12"]:
    """h_{l,r} = [f_l; t_l; f_r; t_r] in F_0 (eq. 3)."""
    return jnp.concatenate([cw.f_l, cw.t_l, cw.f_r, cw.t_r], -1)

"""Object path r(s), theta(s) and the motion it induces under a motion law s(t) (eqs. 17-21).

``path_point`` gives the geometry (values and the first three s-derivatives of the COM
position and of the XYZ Euler angles); ``object_motion`` adds the motion law
(s, s_dot, s_ddot) and returns the rigid-body motion of the box in F_0.

Batching: ``s``, ``s_dot`` and ``s_ddot`` may carry any (broadcastable) leading batch
shape ``*b``; a batch of scenarios goes through ``jax.vmap`` over the Scenario pytree.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model import bspline
from jaxgrasp.model.orientation import (
    angular_acceleration,
    angular_velocity,
    rotation_xyz,
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PathPoint:
    """Path geometry at s: values and s-derivatives (primes are d/ds)."""

    r: Float[Array, "*b 3"]
    """m, COM position r(s) in F_0 (eq. 18a)."""
    dr: Float[Array, "*b 3"]
    """m, r'(s)."""
    ddr: Float[Array, "*b 3"]
    """m, r''(s)."""
    dddr: Float[Array, "*b 3"]
    """m, r'''(s)."""
    theta: Float[Array, "*b 3"]
    """rad, XYZ Euler angles theta(s) (eq. 18b)."""
    dtheta: Float[Array, "*b 3"]
    """rad, theta'(s)."""
    ddtheta: Float[Array, "*b 3"]
    """rad, theta''(s)."""
    dddtheta: Float[Array, "*b 3"]
    """rad, theta'''(s)."""


def path_point(scn, s: Float[ArrayLike, "*b"]) -> PathPoint:
    """r(s), theta(s) and their first three s-derivatives (eqs. 17-18).

    Uses ``scn.position`` (n, 3), ``scn.euler_xyz`` (n, 3) and the static ``scn.degree``.
    """
    rs = bspline.evaluate(scn.position, s, scn.degree, nderiv=3)
    ts = bspline.evaluate(scn.euler_xyz, s, scn.degree, nderiv=3)
    return PathPoint(
        r=rs[..., 0, :], dr=rs[..., 1, :], ddr=rs[..., 2, :], dddr=rs[..., 3, :],
        theta=ts[..., 0, :], dtheta=ts[..., 1, :], ddtheta=ts[..., 2, :],
        dddtheta=ts[..., 3, :],
    )


def object_pose(
    scn, s: Float[ArrayLike, "*b"]
) -> tuple[Float[Array, "*b 3"], Float[Array, "*b 3 3"]]:
    """COM position r(s) (m, F_0) and rotation R(s) = R_xyz(theta(s)) (F_b -> F_0)."""
    r = bspline.evaluate(scn.position, s, scn.degree, nderiv=0)[..., 0, :]
    theta = bspline.evaluate(scn.euler_xyz, s, scn.degree, nderiv=0)[..., 0, :]
    return r, rotation_xyz(theta)


def path_rates(
    scn, s: Float[ArrayLike, "*b"]
) -> tuple[Float[Array, "*b 3"], Float[Array, "*b 3"]]:
    """Geometric velocities per unit s: (r'(s) in m, omega'(s) = A(theta) theta' in rad).

    The object twist is [r' s_dot; omega' s_dot] (eqs. 19a, 20a, 21a).
    """
    pp = path_point(scn, s)
    return pp.dr, angular_velocity(pp.theta, pp.dtheta)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ObjectMotion:
    """Rigid-body motion of the box at one instant, all vectors in F_0."""

    r: Float[Array, "*b 3"]
    """m, COM position."""
    r_dot: Float[Array, "*b 3"]
    """m/s, r' s_dot (eq. 19a)."""
    r_ddot: Float[Array, "*b 3"]
    """m/s^2, r'' s_dot^2 + r' s_ddot (eq. 19b)."""
    R: Float[Array, "*b 3 3"]
    """rotation F_b -> F_0, Rx Ry Rz (theta)."""
    omega: Float[Array, "*b 3"]
    """rad/s, A theta_dot (eq. 21a)."""
    omega_dot: Float[Array, "*b 3"]
    """rad/s^2, A theta_ddot + A_dot theta_dot (eq. 21b)."""
    theta: Float[Array, "*b 3"]
    """rad, XYZ Euler angles."""
    theta_dot: Float[Array, "*b 3"]
    """rad/s, theta' s_dot (eq. 20a)."""
    theta_ddot: Float[Array, "*b 3"]
    """rad/s^2, theta'' s_dot^2 + theta' s_ddot (eq. 20b)."""


def motion_from_path_point(
    pp: PathPoint, s_dot: Float[ArrayLike, "*#b"], s_ddot: Float[ArrayLike, "*#b"]
) -> ObjectMotion:
    """ObjectMotion from precomputed path geometry and the motion law (eqs. 19-21)."""
    return motion_from_geometry(_geometry(pp), s_dot, s_ddot)


def object_motion(
    scn,
    s: Float[ArrayLike, "*#b"],
    s_dot: Float[ArrayLike, "*#b"],
    s_ddot: Float[ArrayLike, "*#b"],
) -> ObjectMotion:
    """Object motion in F_0 for the motion law (s, s_dot 1/s, s_ddot 1/s^2) (eqs. 19-21).

    ``s``, ``s_dot``, ``s_ddot`` broadcast against each other.
    """
    return motion_from_path_point(path_point(scn, s), s_dot, s_ddot)


__all__ = [
    "PathPoint",
    "ObjectMotion",
    "path_point",
    "object_pose",
    "path_rates",
    "object_motion",
    "motion_from_path_point",
]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PathGeometry:
    """Everything the object motion needs from s alone (primes are d/ds).

    The motion is then algebraic in (s_dot, s_ddot) (:func:`motion_from_geometry`):
    r_dot = r' s_dot, r_ddot = r'' s_dot^2 + r' s_ddot, omega = w1 s_dot and
    omega_dot = w2 s_dot^2 + w1 s_ddot, with w1 = A(theta) theta' and
    w2 = A theta'' + A_dot(theta, theta') theta' (A_dot is linear in its rate argument).
    """
    r: Float[Array, "*b 3"]
    R: Float[Array, "*b 3 3"]
    dr: Float[Array, "*b 3"]
    ddr: Float[Array, "*b 3"]
    w1: Float[Array, "*b 3"]
    """rad, omega per unit s_dot (F_0)."""
    w2: Float[Array, "*b 3"]
    """rad, omega_dot per unit s_dot^2 (F_0)."""
    theta: Float[Array, "*b 3"]
    dtheta: Float[Array, "*b 3"]
    ddtheta: Float[Array, "*b 3"]


def path_geometry(scn, s: Float[ArrayLike, "*b"]) -> PathGeometry:
    """The s-only part of the object motion at s (see :class:`PathGeometry`)."""
    return _geometry(path_point(scn, s))


def _geometry(pp: PathPoint) -> PathGeometry:
    return PathGeometry(
        r=pp.r, R=rotation_xyz(pp.theta), dr=pp.dr, ddr=pp.ddr,
        w1=angular_velocity(pp.theta, pp.dtheta),
        w2=angular_acceleration(pp.theta, pp.dtheta, pp.ddtheta),
        theta=pp.theta, dtheta=pp.dtheta, ddtheta=pp.ddtheta)


def motion_from_geometry(
    geo: PathGeometry, s_dot: Float[ArrayLike, "*#b"], s_ddot: Float[ArrayLike, "*#b"]
) -> ObjectMotion:
    """ObjectMotion from the path geometry and the motion law (eqs. 19-21)."""
    sd = jnp.asarray(s_dot, dtype=jnp.float64)[..., None]
    sdd = jnp.asarray(s_ddot, dtype=jnp.float64)[..., None]
    sd2 = sd * sd
    r_dot = geo.dr * sd
    shape = r_dot.shape
    bc = lambda x: jnp.broadcast_to(x, shape)  # noqa: E731
    return ObjectMotion(
        r=bc(geo.r), r_dot=r_dot, r_ddot=geo.ddr * sd2 + geo.dr * sdd,
        R=jnp.broadcast_to(geo.R, shape + (3,)),
        omega=geo.w1 * sd, omega_dot=geo.w2 * sd2 + geo.w1 * sdd,
        theta=bc(geo.theta), theta_dot=geo.dtheta * sd,
        theta_ddot=geo.ddtheta * sd2 + geo.dtheta * sdd)

"""XYZ Euler angles: rotation matrix and angular-velocity kinematics (eqs. 21-22).

theta = [theta_x, theta_y, theta_z], R = Rx(theta_x) Ry(theta_y) Rz(theta_z) maps F_b
coordinates to F_0. Angular velocity and acceleration are expressed in F_0:
omega = A(theta) theta_dot, omega_dot = A theta_ddot + A_dot theta_dot.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxgrasp.model.frames import bmm, rot_x, rot_y, rot_z


def rotation_xyz(theta: Float[ArrayLike, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """R = Rx(theta_x) Ry(theta_y) Rz(theta_z), F_b -> F_0 (rad -> dimensionless)."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    return bmm(bmm(rot_x(theta[..., 0]), rot_y(theta[..., 1])), rot_z(theta[..., 2]))


def euler_rate_matrix(theta: Float[ArrayLike, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """A(theta) of eq. (22): omega = A theta_dot, omega in F_0.

    Columns: x_0, Rx(theta_x) y, Rx(theta_x) Ry(theta_y) z.
    """
    theta = jnp.asarray(theta, dtype=jnp.float64)
    cx, sx = jnp.cos(theta[..., 0]), jnp.sin(theta[..., 0])
    cy, sy = jnp.cos(theta[..., 1]), jnp.sin(theta[..., 1])
    o, i = jnp.zeros_like(cx), jnp.ones_like(cx)
    return jnp.stack(
        [
            jnp.stack([i, o, sy], -1),
            jnp.stack([o, cx, -sx * cy], -1),
            jnp.stack([o, sx, cx * cy], -1),
        ],
        -2,
    )


def euler_rate_matrix_dot(
    theta: Float[ArrayLike, "*b 3"], theta_dot: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 3 3"]:
    """Time derivative A_dot(theta, theta_dot) of eq. (22), 1/s."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    theta_dot = jnp.asarray(theta_dot, dtype=jnp.float64)
    cx, sx = jnp.cos(theta[..., 0]), jnp.sin(theta[..., 0])
    cy, sy = jnp.cos(theta[..., 1]), jnp.sin(theta[..., 1])
    wx, wy = theta_dot[..., 0], theta_dot[..., 1]
    o = jnp.zeros_like(cx * wx)
    return jnp.stack(
        [
            jnp.stack([o, o, cy * wy], -1),
            jnp.stack([o, -sx * wx, -cx * cy * wx + sx * sy * wy], -1),
            jnp.stack([o, cx * wx, -sx * cy * wx - cx * sy * wy], -1),
        ],
        -2,
    )


def angular_velocity(
    theta: Float[ArrayLike, "*b 3"], theta_dot: Float[ArrayLike, "*b 3"]
) -> Float[Array, "*b 3"]:
    """omega = A(theta) theta_dot (eq. 21a), rad/s in F_0."""
    theta_dot = jnp.asarray(theta_dot, dtype=jnp.float64)
    return jnp.einsum("...ij,...j->...i", euler_rate_matrix(theta), theta_dot)


def angular_acceleration(
    theta: Float[ArrayLike, "*b 3"],
    theta_dot: Float[ArrayLike, "*b 3"],
    theta_ddot: Float[ArrayLike, "*b 3"],
) -> Float[Array, "*b 3"]:
    """omega_dot = A theta_ddot + A_dot theta_dot (eq. 21b), rad/s^2 in F_0."""
    theta_dot = jnp.asarray(theta_dot, dtype=jnp.float64)
    theta_ddot = jnp.asarray(theta_ddot, dtype=jnp.float64)
    A = euler_rate_matrix(theta)
    A_dot = euler_rate_matrix_dot(theta, theta_dot)
    return jnp.einsum("...ij,...j->...i", A, theta_ddot) + jnp.einsum(
        "...ij,...j->...i", A_dot, theta_dot
    )

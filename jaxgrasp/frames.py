"""Fixed frames of MODEL.md: contact frame F_l in F_b, tool frames, base placement.

All rotations map the named frame's coordinates into the parent frame's: ``R_BL @ v_l``
gives the F_b coordinates of a vector known in F_l.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

R_BL = jnp.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
"""(3, 3) columns x_l = +z_b, y_l = -y_b, z_l = +x_b expressed in F_b."""

R_L_TOOL_LEFT = jnp.eye(3)
"""(3, 3) left tool (flange) axes in F_l: z_tool = +z_l, x_tool = +x_l."""

R_L_TOOL_RIGHT = jnp.diag(jnp.array([1.0, -1.0, -1.0]))
"""(3, 3) right tool axes in F_l: z_tool = -z_l, x_tool = +x_l, y_tool = -y_l."""


def skew(v: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Skew-symmetric matrix with skew(a) @ b = a x b."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def rot_x(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    c, s, o, i = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([i, o, o], -1), jnp.stack([o, c, -s], -1), jnp.stack([o, s, c], -1)], -2)


def rot_y(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    c, s, o, i = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, o, s], -1), jnp.stack([o, i, o], -1), jnp.stack([-s, o, c], -1)], -2)


def rot_z(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    c, s, o, i = jnp.cos(a), jnp.sin(a), jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, -s, o], -1), jnp.stack([s, c, o], -1), jnp.stack([o, o, i], -1)], -2)


def bmm(A, B):
    """Matrix product A @ B of small matrices over batch axes, as broadcast-multiply-sum.

    XLA's CPU back end runs a batched ``dot_general`` as one tiny GEMM call per batch
    element; for 3x3 and 4x4 factors an elementwise product and sum fuses into one loop
    and is many times faster (and needs no thread-pool work). Works for numpy too.
    """
    return (A[..., :, :, None] * B[..., None, :, :]).sum(-2)


def solve_small(A, b):
    """x = A^-1 b for small square matrices A (..., n, n) and b (..., n), by Gaussian
    elimination with partial pivoting unrolled over the n columns.

    Elementwise jnp operations only, no LAPACK call: XLA's CPU back end runs a batched
    ``jnp.linalg.solve`` as per-element LAPACK calls on its thread pool, which is slow for
    6x6 blocks and has wedged that pool (every thread asleep) inside large jitted solves.
    Differentiable; the pivot choice is piecewise constant.
    """
    A = jnp.asarray(A)
    b = jnp.asarray(b)
    n = A.shape[-1]
    batch = jnp.broadcast_shapes(A.shape[:-2], b.shape[:-1])
    M = jnp.concatenate([jnp.broadcast_to(A, batch + (n, n)),
                         jnp.broadcast_to(b, batch + (n,))[..., None]], -1)   # (..., n, n+1)
    rows = jnp.arange(n)
    for k in range(n - 1):
        p = k + jnp.argmax(jnp.abs(M[..., k:, k]), axis=-1)                    # (...)
        p = p[..., None]
        perm = jnp.where(rows == k, p, jnp.where(rows == p, k, rows))          # swap k <-> p
        M = jnp.take_along_axis(M, perm[..., :, None], axis=-2)
        f = M[..., k + 1:, k] / M[..., k, k][..., None]
        M = M.at[..., k + 1:, :].add(-f[..., :, None] * M[..., k, None, :])
    x = [None] * n
    for k in reversed(range(n)):
        acc = M[..., k, n]
        for j in range(k + 1, n):
            acc = acc - M[..., k, j] * x[j]
        x[k] = acc / M[..., k, k]
    return jnp.stack(x, -1)


def rotation_rpy(rpy: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll), rpy = [roll, pitch, yaw]."""
    return bmm(bmm(rot_z(rpy[..., 2]), rot_y(rpy[..., 1])), rot_x(rpy[..., 0]))


def homogeneous(R: Float[Array, "*b 3 3"], p: Float[Array, "*b 3"]) -> Float[Array, "*b 4 4"]:
    """4x4 transform from rotation and translation."""
    top = jnp.concatenate([R, p[..., :, None]], -1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0]), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def base_transform(xyz: Float[Array, "*b 3"], rpy: Float[Array, "*b 3"]) -> Float[Array, "*b 4 4"]:
    """Pose of a robot base in F_0 from the scenario's ``xyz``/``rpy``."""
    return homogeneous(rotation_rpy(rpy), xyz)


def contact_offsets(scn) -> tuple[jax.Array, jax.Array]:
    """{r_BE_l}_l = [e_x, e_y, -w_b/2] and {r_BE_r}_l = [e_x, e_y, +w_b/2] (eq. 16), in F_l."""
    ex, ey = scn.com_offset[..., 0], scn.com_offset[..., 1]
    half = 0.5 * scn.width
    return jnp.stack([ex, ey, -half], -1), jnp.stack([ex, ey, half], -1)

"""Fixed frames of docs/model.md: contact frame F_l in F_b, tool frames, base placement.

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


def _lu_small(A):
    """Unrolled LU factorisation with partial pivoting of small matrices A (..., n, n).

    Returns (LU, perms): U on and above the diagonal, the elimination multipliers below it,
    and the n-1 row permutations (each (..., n) int) applied before each column's step.
    """
    n = A.shape[-1]
    rows = jnp.arange(n)
    M = A
    perms = []
    for k in range(n - 1):
        p = (k + jnp.argmax(jnp.abs(M[..., k:, k]), axis=-1))[..., None]
        perm = jnp.where(rows == k, p, jnp.where(rows == p, k, rows))          # swap k <-> p
        M = jnp.take_along_axis(M, perm[..., :, None], axis=-2)
        f = M[..., k + 1:, k] / M[..., k, k][..., None]
        M = M.at[..., k + 1:, k + 1:].add(-f[..., :, None] * M[..., k, None, k + 1:])
        M = M.at[..., k + 1:, k].set(f)
        perms.append(perm)
    return M, perms


def _lu_apply(LU, perms, b):
    """x = A^-1 b from :func:`_lu_small`'s factors; linear in b (so it transposes)."""
    n = LU.shape[-1]
    y = b
    for perm in perms:              # P b: the swaps also moved the stored multipliers
        y = jnp.take_along_axis(y, perm, axis=-1)
    for k in range(n - 1):          # L y = P b (unit lower triangle)
        y = y.at[..., k + 1:].add(-LU[..., k + 1:, k] * y[..., k, None])
    x = [None] * n
    for k in reversed(range(n)):
        acc = y[..., k]
        for j in range(k + 1, n):
            acc = acc - LU[..., k, j] * x[j]
        x[k] = acc / LU[..., k, k]
    return jnp.stack(x, -1)


@jax.custom_jvp
def solve_small(A, b):
    """x = A^-1 b for small square matrices A (..., n, n) and b (..., n), by an LU
    factorisation with partial pivoting unrolled over the n columns.

    Elementwise jnp operations only, no LAPACK call: XLA's CPU back end runs a batched
    ``jnp.linalg.solve`` as per-element LAPACK calls on its thread pool, which is slow for
    6x6 blocks and has wedged that pool (every thread asleep) inside large jitted solves.
    Differentiable through a custom JVP, dx = A^-1 (db - dA x), which reuses the factors:
    derivatives never trace through the elimination itself (this keeps the compiled
    second derivatives of the full formulation small). The pivot choice is piecewise
    constant.
    """
    A, b = _broadcast_system(A, b)
    return _lu_apply(*_lu_small(A), b)


def _broadcast_system(A, b):
    """A (..., n, n) and b (..., n) broadcast to one common batch shape."""
    A = jnp.asarray(A)
    b = jnp.asarray(b)
    batch = jnp.broadcast_shapes(A.shape[:-2], b.shape[:-1])
    n = A.shape[-1]
    return jnp.broadcast_to(A, batch + (n, n)), jnp.broadcast_to(b, batch + (n,))


def factor_small(A):
    """The factors of :func:`solve_small` (an LU with partial pivoting, unrolled), for
    :func:`solve_factored` with several right-hand sides. Autodiff goes through the
    elimination itself (without :func:`solve_small`'s rule that reuses the factors): a
    caller that needs a derivative builds it from the factors' solves, as the full form's
    RK4 sensitivity does."""
    return _lu_small(jnp.asarray(A))


def solve_factored(factors, B):
    """X = A^-1 B from :func:`factor_small`'s factors of A (..., n, n), B (..., n, k): the
    triangular solves vmapped over the k columns."""
    LU, perms = factors
    return jax.vmap(lambda b: _lu_apply(LU, perms, b), in_axes=-1, out_axes=-1)(jnp.asarray(B))


@solve_small.defjvp
def _solve_small_jvp(primals, tangents):
    A, b = _broadcast_system(*primals)
    dA, db = _broadcast_system(*tangents)
    LU, perms = _lu_small(A)
    x = _lu_apply(LU, perms, b)
    return x, _lu_apply(LU, perms, db - jnp.sum(dA * x[..., None, :], -1))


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

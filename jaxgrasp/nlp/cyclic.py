"""Block cyclic reduction: a solve of a symmetric positive definite block-tridiagonal system
in ceil(log2 K) levels instead of a K-step sweep.

Each level eliminates the odd-numbered blocks (independent of each other: one batched
Cholesky of their diagonal blocks) and leaves a block-tridiagonal Schur complement on the
even-numbered ones, half the size; the back substitution walks the levels back. This is the
block Cholesky factorisation of the matrix in the nested-dissection (odd-even) order, so it
is backward stable for SPD matrices as the sequential sweep of :mod:`jaxgrasp.nlp.blocktri` is,
and a matrix that is not positive definite shows as a non-finite result in both. The work
is ~2x the sweep's, but the depth (the number of dependent kernels) is log2 K instead of K:
what a batched solve on a GPU pays for (``benchmarks/solver_throughput.py``).

With D_i the diagonal blocks and E_i = A[i, i+1] (A[i+1, i] = E_i'), eliminating the odd
block 2m+1 between the even ones 2m and 2m+2 with F = D^-1 E_2m', G = D^-1 E_2m+1, h = D^-1 b:

    D'_m = D_2m - E_2m F_m - E_2m-1' G_m-1,   E'_m = -E_2m G_m,
    b'_m = b_2m - E_2m h_m - E_2m-1' h_m-1,   x_2m+1 = h_m - F_m x_2m - G_m x_2m+2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp import smallchol


def cholesky(A: Array, unrolled: bool = False) -> Array:
    """The blocks' Cholesky factors: the batched library call, or (``unrolled``)
    :mod:`jaxgrasp.nlp.smallchol`'s elementwise one."""
    return smallchol.cholesky(A) if unrolled else jnp.linalg.cholesky(A)


def chol_solve(L: Array, B: Array, unrolled: bool = False) -> Array:
    """(L L')^-1 B for the blocks (batched triangular solves, or unrolled substitutions)."""
    if unrolled:
        return smallchol.chol_solve(L, B)
    y = jax.scipy.linalg.solve_triangular(L, B, lower=True)
    return jax.scipy.linalg.solve_triangular(L, y, lower=True, trans=1)


def _pad_odd(D: Array, E: Array, b: Array) -> tuple[Array, Array, Array]:
    """Append an identity block (zero coupling, zero right-hand side) when K is even, so that
    every odd block has an even neighbour on both sides."""
    K, n = D.shape[0], D.shape[1]
    if K % 2 == 1:
        return D, E, b
    D = jnp.concatenate([D, jnp.eye(n, dtype=D.dtype)[None]], 0)
    E = jnp.concatenate([E, jnp.zeros((1, n, n), E.dtype)], 0)
    b = jnp.concatenate([b, jnp.zeros((1,) + b.shape[1:], b.dtype)], 0)
    return D, E, b


def block_tridiag_solve_cr(
    D: Float[Array, "K n n"], E: Float[Array, "K-1 n n"], b: Float[Array, "K n r"], unrolled: bool = False
) -> Float[Array, "K n r"]:
    """Solve the SPD block-tridiagonal system (D, E) x = b for r right-hand sides.
    ``unrolled`` (static): the blocks factorised and solved by :mod:`jaxgrasp.nlp.smallchol`
    (elementwise operations) instead of the batched library calls."""
    K = D.shape[0]
    if K == 1:
        return chol_solve(cholesky(D[0], unrolled), b[0], unrolled)[None]
    if K == 2:   # padding would not shrink it: one dense 2n system
        A = jnp.block([[D[0], E[0]], [E[0].T, D[1]]])
        return chol_solve(cholesky(A, unrolled), b.reshape((-1,) + b.shape[2:]), unrolled).reshape(b.shape)
    Dp, Ep, bp = _pad_odd(D, E, b)
    n = D.shape[1]
    D_even, D_odd = Dp[0::2], Dp[1::2]              # (m+1), (m) blocks
    E_left, E_right = Ep[0::2], Ep[1::2]            # E_2m (even -> next odd), E_2m+1 (odd -> next even)
    L = cholesky(D_odd, unrolled)
    rhs = jnp.concatenate([jnp.swapaxes(E_left, -1, -2), E_right, bp[1::2]], -1)   # (m, n, 2n + r)
    X = chol_solve(L, rhs, unrolled)
    F, G, h = X[..., :n], X[..., n:2 * n], X[..., 2 * n:]
    zero_nn = jnp.zeros((1, n, n), D.dtype)
    zero_nr = jnp.zeros((1,) + h.shape[1:], D.dtype)
    # contributions of each odd block to the even block on its right (index m + 1) and left (m)
    D_new = D_even - jnp.concatenate([E_left @ F, zero_nn], 0) \
        - jnp.concatenate([zero_nn, jnp.swapaxes(E_right, -1, -2) @ G], 0)
    b_new = bp[0::2] - jnp.concatenate([E_left @ h, zero_nr], 0) \
        - jnp.concatenate([zero_nr, jnp.swapaxes(E_right, -1, -2) @ h], 0)
    E_new = -(E_left @ G)
    x_even = block_tridiag_solve_cr(D_new, E_new, b_new, unrolled)
    x_odd = h - F @ x_even[:-1] - G @ x_even[1:]
    x = jnp.stack([x_even[:-1], x_odd], 1).reshape((-1,) + x_odd.shape[1:])
    x = jnp.concatenate([x, x_even[-1:]], 0)
    return x[:K]

"""Cholesky factorisation and triangular solves of small blocks, unrolled over the block size.

Elementwise jnp operations only, no LAPACK, cuSOLVER or cuBLAS call: for the many 8x8 blocks
of a batched Newton system those library calls cost more than their arithmetic (on the CPU
a batched call runs one LAPACK call per block; on the GPU a batched potrf / trsm launches
per-block work), while unrolled the whole batch of blocks is O(n^2) fused elementwise
operations (``benchmarks/newton_step_profile.py``). A block that is not positive definite
gives NaN (the square root of a negative pivot) or inf, as ``jnp.linalg.cholesky`` gives NaN;
the callers test the result for finiteness.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def cholesky(A: Float[Array, "*b n n"]) -> Float[Array, "*b n n"]:
    """Lower-triangular L with L L' = A (right-looking: each column's outer product is taken
    off the trailing block at once, n steps of whole-block operations)."""
    n = A.shape[-1]
    idx = jnp.arange(n)
    S = A
    cols = []
    for j in range(n):
        col = jnp.where(idx >= j, S[..., :, j] / jnp.sqrt(S[..., j, j:j + 1]), 0.0)
        cols.append(col)
        if j + 1 < n:
            S = S - col[..., :, None] * col[..., None, :]
    return jnp.stack(cols, -1)


def solve_lower(L: Float[Array, "*b n n"], B: Float[Array, "*b n r"]) -> Float[Array, "*b n r"]:
    """L^-1 B by forward substitution (column-oriented: n steps of whole-block operations)."""
    n = L.shape[-1]
    idx = jnp.arange(n)[:, None]
    rows = []
    for i in range(n):
        x = B[..., i, :] / L[..., i, i, None]
        rows.append(x)
        if i + 1 < n:
            B = B - jnp.where(idx > i, L[..., :, i, None], 0.0) * x[..., None, :]
    return jnp.stack(rows, -2)


def solve_lower_t(L: Float[Array, "*b n n"], B: Float[Array, "*b n r"]) -> Float[Array, "*b n r"]:
    """L'^-1 B by back substitution (column-oriented)."""
    n = L.shape[-1]
    idx = jnp.arange(n)[:, None]
    rows: list = [None] * n
    for i in reversed(range(n)):
        x = B[..., i, :] / L[..., i, i, None]
        rows[i] = x
        if i > 0:
            B = B - jnp.where(idx < i, L[..., i, :, None], 0.0) * x[..., None, :]
    return jnp.stack(rows, -2)


def chol_solve(L: Float[Array, "*b n n"], B: Float[Array, "*b n r"]) -> Float[Array, "*b n r"]:
    """(L L')^-1 B."""
    return solve_lower_t(L, solve_lower(L, B))


def chol_solve_vec(L: Float[Array, "*b n n"], b: Float[Array, "*b n"]) -> Float[Array, "*b n"]:
    """(L L')^-1 b for one right-hand side."""
    return chol_solve(L, b[..., None])[..., 0]

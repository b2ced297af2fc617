"""Block-tridiagonal linear algebra with a dense border, for stage-structured Newton steps.

The Hessian of a direct-collocation problem with stage vectors w_0..w_N and a few global
variables p (here the final time t_e) has the arrowhead-banded form

    [ D_0  E_0                    B_0 ]
    [ E_0' D_1  E_1               B_1 ]
    [      ...  ...  ...          ... ]
    [           E_{N-1}' D_N      B_N ]
    [ B_0' B_1' ...      B_N'     P   ]

It is factorised by a block Cholesky sweep (one ``lax.scan``, O(N n^3)) and the border is
eliminated by a Schur complement on p. Nothing dense of size (N n)^2 is ever formed.
A failed factorisation (matrix not positive definite) shows as a non-finite result, which
the caller detects and answers with more regularisation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxgrasp.nlp import smallchol


def _chol(a: jax.Array) -> jax.Array:
    return jnp.linalg.cholesky(a)


def _tri_solve(L: jax.Array, b: jax.Array, *, trans: bool) -> jax.Array:
    return jax.scipy.linalg.solve_triangular(L, b, lower=True, trans=1 if trans else 0)


def block_tridiag_factor(
    D: Float[Array, "K n n"], E: Float[Array, "K-1 n n"]
) -> tuple[Float[Array, "K n n"], Float[Array, "K-1 n n"]]:
    """Block Cholesky H = L L' of the symmetric block-tridiagonal (D, E).

    Returns the diagonal factors L_k (lower triangular) and the sub-diagonal blocks
    C_k = E_k' L_k^{-T} (so that row k+1 of L is [C_k, L_{k+1}]).
    """
    L0 = _chol(D[0])

    def step(L_prev, de):
        Dk, Ek_prev = de
        # C = E_prev' L_prev^{-T}  <=>  L_prev C' = E_prev
        C = _tri_solve(L_prev, Ek_prev, trans=False).T
        Lk = _chol(Dk - C @ C.T)
        return Lk, (Lk, C)

    _, (Ls, Cs) = jax.lax.scan(step, L0, (D[1:], E))
    return jnp.concatenate([L0[None], Ls], 0), Cs


def block_tridiag_solve(
    L: Float[Array, "K n n"], C: Float[Array, "K-1 n n"], b: Float[Array, "K n r"]
) -> Float[Array, "K n r"]:
    """Solve L L' x = b for r right-hand sides with the factors of ``block_tridiag_factor``."""
    y0 = _tri_solve(L[0], b[0], trans=False)

    def fwd(y_prev, lcb):
        Lk, Ck, bk = lcb
        yk = _tri_solve(Lk, bk - Ck @ y_prev, trans=False)
        return yk, yk

    _, ys = jax.lax.scan(fwd, y0, (L[1:], C, b[1:]))
    y = jnp.concatenate([y0[None], ys], 0)
    xK = _tri_solve(L[-1], y[-1], trans=True)

    def bwd(x_next, lcy):
        Lk, Ck, yk = lcy  # C_k couples block k (columns) and k+1 (rows)
        xk = _tri_solve(Lk, yk - Ck.T @ x_next, trans=True)
        return xk, xk

    _, xs = jax.lax.scan(bwd, xK, (L[:-1], C, y[:-1]), reverse=True)
    return jnp.concatenate([xs, xK[None]], 0)


def bordered_solve(
    D: Float[Array, "K n n"],
    E: Float[Array, "K-1 n n"],
    B: Float[Array, "K n p"],
    P: Float[Array, "p p"],
    g_w: Float[Array, "K n"],
    g_p: Float[Array, "p"],
    method: str = "sequential",
) -> tuple[Float[Array, "K n"], Float[Array, "p"], jax.Array]:
    """Solve the arrowhead system H [dw; dp] = -[g_w; g_p] (see module docstring).

    ``method``: "sequential" (the block Cholesky sweep), "cyclic" (block cyclic
    reduction, :mod:`jaxgrasp.nlp.cyclic`: depth log2 K instead of K) or "cyclic-unrolled"
    (the same with every block, and the border's Schur complement, factorised by
    :mod:`jaxgrasp.nlp.smallchol`'s elementwise operations: no library call per step). Returns (dw, dp, ok)
    where ``ok`` is False when H is not numerically positive definite (a block Cholesky
    pivot or the Schur complement failed).
    """
    rhs = jnp.concatenate([g_w[..., None], B], -1)  # (K, n, 1 + p)
    unrolled = method == "cyclic-unrolled"
    if method in ("cyclic", "cyclic-unrolled"):
        from jaxgrasp.nlp.cyclic import block_tridiag_solve_cr

        sol = block_tridiag_solve_cr(D, E, rhs, unrolled)
        L = sol
    elif method == "sequential":
        L, C = block_tridiag_factor(D, E)
        sol = block_tridiag_solve(L, C, rhs)
    else:
        raise ValueError(f"bordered_solve: method = {method!r}: expected 'sequential', 'cyclic' or 'cyclic-unrolled'")
    y, X = sol[..., 0], sol[..., 1:]
    S = P - jnp.einsum("kip,kiq->pq", B, X)
    r = -g_p + jnp.einsum("kip,ki->p", B, y)
    if unrolled:
        Ls = smallchol.cholesky(S)
        dp = smallchol.chol_solve_vec(Ls, r)
    else:
        Ls = jnp.linalg.cholesky(S)
        dp = jax.scipy.linalg.cho_solve((Ls, True), r)
    dw = -y - jnp.einsum("kip,p->ki", X, dp)
    ok = jnp.all(jnp.isfinite(L)) & jnp.all(jnp.isfinite(Ls)) & jnp.all(jnp.isfinite(dw))
    ok = ok & jnp.all(jnp.isfinite(dp))
    return dw, dp, ok

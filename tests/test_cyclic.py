"""Block cyclic reduction against the sequential block Cholesky and a dense solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.nlp import blocktri
from jaxgrasp.nlp.cyclic import block_tridiag_solve_cr


def _random_spd(rng, K, n, cond):
    """A random SPD block-tridiagonal matrix with condition number about ``cond``."""
    A = np.zeros((K * n, K * n))
    for i in range(K):
        M = rng.normal(size=(n, n))
        A[i * n:(i + 1) * n, i * n:(i + 1) * n] = M @ M.T
        if i + 1 < K:
            A[i * n:(i + 1) * n, (i + 1) * n:(i + 2) * n] = rng.normal(size=(n, n))
    A = (A + A.T) / 2
    w = np.linalg.eigvalsh(A)
    # shift the spectrum to [lam_max / cond, ...]: SPD with the asked-for conditioning
    A += np.eye(K * n) * (max(w[-1], 1.0) / cond - w[0])
    D = np.stack([A[i * n:(i + 1) * n, i * n:(i + 1) * n] for i in range(K)])
    E = np.stack([A[i * n:(i + 1) * n, (i + 1) * n:(i + 2) * n] for i in range(K - 1)]) if K > 1 \
        else np.zeros((0, n, n))
    return A, D, E


@pytest.mark.parametrize("K, unrolled", [(K, False) for K in (1, 2, 3, 7, 8, 21, 101)]
                         + [(K, True) for K in (1, 2, 8, 101)])   # unrolled: each size compiles for ~10 s
@pytest.mark.slow
@pytest.mark.parametrize("cond", [1e2, 1e10])
def test_cyclic_reduction_matches_block_cholesky_and_dense(K, cond, unrolled):
    rng = np.random.default_rng(K * 7 + int(np.log10(cond)))
    n, r = 8, 3
    A, D, E = _random_spd(rng, K, n, cond)
    b = rng.normal(size=(K, n, r))
    solve = jax.jit(block_tridiag_solve_cr, static_argnums=3)
    x_cr = np.asarray(solve(jnp.asarray(D), jnp.asarray(E), jnp.asarray(b), unrolled))
    L, C = blocktri.block_tridiag_factor(jnp.asarray(D), jnp.asarray(E))
    x_seq = np.asarray(blocktri.block_tridiag_solve(L, C, jnp.asarray(b)))
    x_dense = np.linalg.solve(A, b.reshape(K * n, r)).reshape(K, n, r)
    scale = np.abs(x_dense).max()
    # both are backward stable: forward errors within cond * eps of each other and of the dense LU
    tol = max(1e-12, cond * 1e-15) * 50
    np.testing.assert_allclose(x_cr, x_dense, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(x_cr, x_seq, atol=tol * scale, rtol=0)
    resid = np.abs(A @ x_cr.reshape(K * n, r) - b.reshape(K * n, r)).max()
    assert resid <= 1e-10 * np.abs(A).max() * scale


@pytest.mark.slow
@pytest.mark.parametrize("unrolled", [False, True])
def test_not_positive_definite_gives_non_finite(unrolled):
    rng = np.random.default_rng(0)
    _, D, E = _random_spd(rng, 9, 4, 1e3)
    D = D.copy()
    D[5] = -np.eye(4)
    x = block_tridiag_solve_cr(jnp.asarray(D), jnp.asarray(E), jnp.ones((9, 4, 1)), unrolled)
    assert not np.all(np.isfinite(np.asarray(x)))


def test_batched_under_vmap():
    rng = np.random.default_rng(1)
    mats = [_random_spd(rng, 11, 5, 1e4) for _ in range(4)]
    D = jnp.asarray(np.stack([m[1] for m in mats]))
    E = jnp.asarray(np.stack([m[2] for m in mats]))
    b = jnp.asarray(rng.normal(size=(4, 11, 5, 2)))
    xs = jax.jit(jax.vmap(block_tridiag_solve_cr))(D, E, b)
    for i, (A, _, _) in enumerate(mats):
        np.testing.assert_allclose(np.asarray(xs[i]).reshape(-1, 2), np.linalg.solve(A, np.asarray(b[i]).reshape(-1, 2)),
                                   rtol=1e-8, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("cond", [1e3, 1e9])
def test_bordered_solve_cyclic_equals_sequential(cond):
    """The arrowhead (border on the final time) solve by either method."""
    rng = np.random.default_rng(int(np.log10(cond)))
    K, n, p = 21, 8, 1
    A, D, E = _random_spd(rng, K, n, cond)
    B = rng.normal(size=(K, n, p)) * 0.1
    X = np.linalg.solve(A, B.reshape(K * n, p))
    P = B.reshape(K * n, p).T @ X + np.eye(p)          # corner making the whole matrix SPD
    g_w, g_p = rng.normal(size=(K, n)), rng.normal(size=p)
    args = [jnp.asarray(a) for a in (D, E, B, P, g_w, g_p)]
    seq = blocktri.bordered_solve(*args)
    cyc = blocktri.bordered_solve(*args, method="cyclic")
    unr = blocktri.bordered_solve(*args, method="cyclic-unrolled")
    assert bool(seq[2]) and bool(cyc[2]) and bool(unr[2])
    H = np.block([[A, B.reshape(K * n, p)], [B.reshape(K * n, p).T, P]])
    ref = np.linalg.solve(H, -np.concatenate([g_w.ravel(), g_p]))
    tol = 1e-14 * np.linalg.cond(H) * np.abs(ref).max()        # backward-stable solves
    for dw, dp in (seq[:2], cyc[:2], unr[:2]):
        np.testing.assert_allclose(np.concatenate([np.asarray(dw).ravel(), np.asarray(dp)]), ref, atol=tol, rtol=0)
    with pytest.raises(ValueError, match="'sequential', 'cyclic' or 'cyclic-unrolled'"):
        blocktri.bordered_solve(*args, method="qr")

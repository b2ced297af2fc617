"""The unrolled small-block Cholesky and triangular solves against LAPACK (numpy / scipy)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxgrasp.nlp import smallchol


def _spd(rng, batch, n, cond):
    Q = np.linalg.qr(rng.normal(size=batch + (n, n)))[0]
    ev = np.geomspace(1.0, cond, n)
    return np.einsum("...ij,...j,...kj->...ik", Q, ev, Q)


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 8, 13])
@pytest.mark.parametrize("cond", [1e1, 1e10])
def test_cholesky_and_solves_match_lapack(n, cond):
    rng = np.random.default_rng(n)
    A = _spd(rng, (5, 3), n, cond)
    B = rng.normal(size=(5, 3, n, 4))
    L = np.asarray(jax.jit(smallchol.cholesky)(jnp.asarray(A)))
    L_ref = np.linalg.cholesky(A)
    np.testing.assert_allclose(L, L_ref, rtol=0, atol=1e-12 * np.sqrt(cond) * np.abs(L_ref).max())
    assert np.all(np.triu(L, 1) == 0.0)
    for fn, lower_t in ((smallchol.solve_lower, False), (smallchol.solve_lower_t, True)):
        got = np.asarray(jax.jit(fn)(jnp.asarray(L_ref), jnp.asarray(B)))
        ref = np.stack([[scipy.linalg.solve_triangular(L_ref[i, j], B[i, j], lower=True, trans=int(lower_t))
                         for j in range(3)] for i in range(5)])
        np.testing.assert_allclose(got, ref, rtol=1e-12 * cond, atol=1e-12 * cond * np.abs(ref).max())
    x = np.asarray(jax.jit(smallchol.chol_solve)(jnp.asarray(L_ref), jnp.asarray(B)))
    resid = np.einsum("...ij,...jr->...ir", A, x) - B
    assert np.max(np.abs(resid)) <= 1e-14 * cond * np.abs(B).max() * n
    xv = np.asarray(smallchol.chol_solve_vec(jnp.asarray(L_ref), jnp.asarray(B[..., 0])))
    np.testing.assert_allclose(xv, x[..., 0], rtol=0, atol=1e-12 * np.abs(x).max())


def test_a_block_that_is_not_positive_definite_gives_a_non_finite_factor():
    A = np.eye(4)
    A[2, 2] = -1e-3
    good = np.eye(4) * 2.0
    L = np.asarray(smallchol.cholesky(jnp.asarray(np.stack([A, good]))))
    assert not np.all(np.isfinite(L[0]))
    np.testing.assert_allclose(L[1], np.sqrt(2.0) * np.eye(4))

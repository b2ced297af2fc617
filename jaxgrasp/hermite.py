"""Piecewise quintic Hermite tables of smooth functions of one variable.

``tabulate(f, K)`` cuts [0, 1] into K equal pieces and, on each, takes f: R -> R^m and its
first two derivatives (exactly, by nested forward mode) at two interior points t = 0.1 and
0.9 of the piece; ``evaluate(table, s)`` is the quintic that matches those six values on
the piece that holds s. The interpolant is exact for polynomials of degree <= 5 and its
error is |f^(6)| h^6 |(t - 0.1)^3 (t - 0.9)^3| / 720 <= 5.7e-6 |f^(6)| h^6 (h = 1/K; h^5,
h^4 orders for the first two derivatives). Outside [0, 1] the end pieces are extrapolated.

The sample points lie inside the pieces, so a function that is smooth on each piece but
not across piece ends (a B-spline's top derivative jumps at its knots) is still
interpolated to that order when the pieces refine the spline's spans; the interpolant is
then continuous across piece ends only to within its error (~1e-12 for the planner's use).

The planner uses it for the s-only point features (q'(s) of the IK, the path geometry):
one exact evaluation per sample when the problem is set up, then a polynomial per
constraint point and Newton iteration instead of the closed-form IK and its Taylor jet.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float


def jet2(f: Callable[[Array], Array], s: Float[ArrayLike, ""]) -> Float[Array, "3 m"]:
    """(f, f', f'') at the scalar s, by nested forward mode."""
    s = jnp.asarray(s, dtype=jnp.float64)

    def f1(x):
        return jax.jvp(f, (x,), (jnp.ones_like(x),))

    (v, d1), (_, d2) = jax.jvp(f1, (s,), (jnp.ones_like(s),))
    return jnp.stack([v, d1, d2])


_T_SAMPLE = (0.1, 0.9)


def _coefficient_map() -> np.ndarray:
    """6x6 map from [f, f_t, f_tt] at t = 0.1 and 0.9 to the monomial coefficients c_0..c_5."""
    rows = []
    for t in _T_SAMPLE:
        k = np.arange(6)
        rows.append(t ** k)
        rows.append(np.where(k >= 1, k * t ** np.maximum(k - 1, 0), 0.0))
        rows.append(np.where(k >= 2, k * (k - 1) * t ** np.maximum(k - 2, 0), 0.0))
    return np.linalg.inv(np.array(rows))


_CMAP = _coefficient_map()


def tabulate(f: Callable[[Array], Array], pieces: int, chunk: int = 16) -> Float[Array, "K 6 m"]:
    """Monomial coefficients (in the piece's local t in [0, 1]) of the quintic on each of the
    ``pieces`` uniform pieces of [0, 1]; see the module docstring.

    The 2 ``pieces`` jets are computed ``chunk`` at a time (``lax.map``): a jet of the IK
    keeps ~26 kB of intermediates, so all at once would hold ~13 MB per problem of a batch
    (54 GB at 4,096 problems).
    """
    h = 1.0 / pieces
    left = jnp.arange(pieces) * h
    data = []
    for t in _T_SAMPLE:
        j = jax.lax.map(lambda x: jet2(f, x), left + t * h, batch_size=chunk)   # (K, 3, m)
        data.append(j * jnp.array([1.0, h, h * h])[None, :, None])   # d/dt = h d/ds
    data = jnp.concatenate(data, 1)                                    # (K, 6, m)
    return jnp.einsum("ij,kjm->kim", jnp.asarray(_CMAP), data)


def evaluate(table: Float[Array, "K 6 m"], s: Float[ArrayLike, ""]) -> Float[Array, "m"]:
    """The piecewise quintic of ``table`` (from :func:`tabulate`) at the scalar s.

    Differentiable in s (a polynomial on each piece) and in the table.
    """
    K = table.shape[0]
    s = jnp.asarray(s, dtype=table.dtype)
    x = s * K
    i = jnp.clip(jnp.floor(jax.lax.stop_gradient(x)), 0, K - 1).astype(jnp.int32)
    t = x - i
    c = jax.lax.dynamic_index_in_dim(table, i, 0, keepdims=False)   # (6, m)
    out = c[5]
    for k in range(4, -1, -1):
        out = out * t + c[k]
    return out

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
from jaxtyping import Array, ArrayLike, Float, Real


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


def _map_chunked(g: Callable[[Array], Array], pts, chunk: int) -> Array:
    """g at each of the points ``pts``, ``chunk`` at a time (one ``lax.map`` of a vmap; the
    last chunk filled with copies of the last point), stacked along a leading axis."""
    pts = jnp.asarray(pts)
    n = pts.shape[0]
    pts = jnp.concatenate([pts, jnp.full(((-n) % chunk,), pts[-1])])
    out = jax.lax.map(jax.vmap(g), pts.reshape(-1, chunk))
    return out.reshape((-1,) + out.shape[2:])[:n]


def _padded(table: Array, pieces: int, rows: int | None, name: str) -> Array:
    """``table`` (pieces, 6, m) with zero rows appended up to ``rows`` (default: none)."""
    rows = pieces if rows is None else rows
    if rows < pieces:
        raise ValueError(f"{name}: rows = {rows} < pieces = {pieces}")
    return jnp.concatenate([table, jnp.zeros((rows - pieces,) + table.shape[1:], table.dtype)])


def tabulate(f: Callable[[Array], Array], pieces: int, chunk: int = 16, rows: int | None = None
             ) -> Float[Array, "R 6 m"]:
    """Monomial coefficients (in the piece's local t in [0, 1]) of the quintic on each of the
    ``pieces`` uniform pieces of [0, 1]; see the module docstring.

    ``rows`` (>= ``pieces``, default ``pieces``) pads the table with zero rows, so that tables
    of different piece counts share one shape (and one compiled solver); :func:`evaluate`
    then needs the piece count. The 2 ``pieces`` jets are computed ``chunk`` at a time by one
    ``lax.map`` (one traced copy of the jet): a jet of the IK keeps ~26 kB of intermediates,
    so all at once would hold ~13 MB per problem of a batch (54 GB at 4,096 problems).
    """
    h = 1.0 / pieces
    left = jnp.arange(pieces) * h
    pts = jnp.concatenate([left + t * h for t in _T_SAMPLE])          # (2K,)
    jets = _map_chunked(lambda x: jet2(f, x), pts, chunk)              # (2K, 3, m)
    jets = jets * jnp.array([1.0, h, h * h])[None, :, None]            # d/dt = h d/ds
    data = jnp.concatenate([jets[:pieces], jets[pieces:]], 1)          # (K, 6, m)
    table = jnp.einsum("ij,kjm->kim", jnp.asarray(_CMAP), data)
    return _padded(table, pieces, rows, "tabulate")


def _span_map(per_span: int, order: int) -> np.ndarray:
    """(per_span, 6, order + 1) linear map from the values of f at the ``order + 1``
    Chebyshev points of one span to the monomial coefficients of the quintic of each of its
    ``per_span`` pieces (the data of :func:`_coefficient_map` taken from the span's
    Chebyshev interpolant of degree ``order``)."""
    C = np.polynomial.chebyshev
    n = order + 1
    x_nodes = np.cos(np.pi * (np.arange(n) + 0.5) / n)
    to_coef = np.linalg.inv(C.chebvander(x_nodes, order))       # values -> Chebyshev coefficients
    rows = []
    for piece in range(per_span):
        data = []
        for t in _T_SAMPLE:
            x = -1.0 + 2.0 * (piece + t) / per_span             # span-local x in [-1, 1]
            for d in range(3):                                   # d/dt = (2 / per_span) d/dx
                basis = [C.chebval(x, C.chebder(np.eye(n)[k], d)) if d else C.chebval(x, np.eye(n)[k])
                         for k in range(n)]
                data.append(np.asarray(basis) * (2.0 / per_span) ** d)
        rows.append(_CMAP @ np.asarray(data) @ to_coef)           # (6, n)
    return np.stack(rows)


def tabulate_spans(f: Callable[[Array], Array], spans: int, per_span: int, order: int = 24, chunk: int = 16,
                   rows: int | None = None) -> Float[Array, "R 6 m"]:
    """The table of :func:`tabulate` for ``spans * per_span`` pieces from values of f alone.

    On each of the ``spans`` equal spans of [0, 1], f is interpolated at ``order + 1``
    Chebyshev points (first kind, inside the span) and the quintic data of its pieces are
    read off that interpolant: no derivatives of f are traced (the planner's features hold
    a derivative of the IK already), so the program is a fraction of the jet-based one.
    For f analytic on each span (the IK and path geometry of a B-spline path between its
    knots) the interpolant converges geometrically in ``order``; tests/test_hermite.py
    checks the planner's table against the exact jets. ``rows`` pads with zero rows.
    """
    pieces = spans * per_span
    n = order + 1
    x_nodes = np.cos(np.pi * (np.arange(n) + 0.5) / n)
    pts = ((np.arange(spans)[:, None] + (x_nodes[None, :] + 1.0) / 2.0) / spans).reshape(-1)
    vals = _map_chunked(f, pts, chunk).reshape(spans, n, -1)              # (spans, n, m)
    table = jnp.einsum("pin,snm->spim", jnp.asarray(_span_map(per_span, order)), vals)
    return _padded(table.reshape((pieces, 6, table.shape[-1])), pieces, rows, "tabulate_spans")


def evaluate(table: Float[Array, "R 6 m"], s: Float[ArrayLike, ""],
             pieces: Real[ArrayLike, ""] | None = None) -> Float[Array, "m"]:
    """The piecewise quintic of ``table`` (from :func:`tabulate`) at the scalar s.

    ``pieces``: the table's piece count when it is padded (may be traced); default its rows.
    Differentiable in s (a polynomial on each piece) and in the table.
    """
    K = table.shape[0] if pieces is None else pieces
    s = jnp.asarray(s, dtype=table.dtype)
    x = s * jnp.asarray(K, dtype=table.dtype)
    i = jnp.clip(jnp.floor(jax.lax.stop_gradient(x)), 0, jnp.asarray(K) - 1).astype(jnp.int32)
    t = x - i
    c = jax.lax.dynamic_index_in_dim(table, i, 0, keepdims=False)   # (6, m)
    out = c[5]
    for k in range(4, -1, -1):
        out = out * t + c[k]
    return out

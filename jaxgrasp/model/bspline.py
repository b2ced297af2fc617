"""Clamped uniform B-splines (eq. 18): basis functions and their s-derivatives.

The knot vector is static (it depends only on the number of control points n and the
degree d), so every knot difference, and the linear maps that turn lower-degree bases into
derivatives, are numpy constants folded in at trace time. Only the span index and the
polynomial recursion are traced, which keeps the functions jit/vmap-friendly and
differentiable in ``s`` and in the control points.

Evaluation is the full Cox-de Boor table over all ``n + d`` knot intervals with a one-hot
degree-0 basis on the span that contains ``s``. The span index is clipped to the first and
last non-empty spans, so ``s = 1`` falls in the last (closed) span and an ``s`` slightly
outside [0, 1] (a Newton iterate) extrapolates the end polynomial pieces smoothly instead
of dropping to zero.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float


def clamped_knots(n_ctrl: int, degree: int) -> np.ndarray:
    """Clamped uniform knots of docs/model.md (eq. 18).

    ``[0]*(d+1) + linspace interior (n-d-1 knots equally spaced in (0, 1)) + [1]*(d+1)``,
    shape ``(n_ctrl + degree + 1,)``.
    """
    if degree < 1 or n_ctrl <= degree:
        raise ValueError(f"need n_ctrl > degree >= 1, got n_ctrl={n_ctrl}, degree={degree}")
    n_int = n_ctrl - degree - 1
    interior = np.arange(1, n_int + 1, dtype=np.float64) / (n_int + 1)
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _safe_inv(x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x)
    nz = x != 0.0
    out[nz] = 1.0 / x[nz]
    return out


@functools.lru_cache(maxsize=None)
def _tables(n_ctrl: int, degree: int, nderiv: int):
    """Static constants: knots, Cox-de Boor inverse denominators, derivative maps."""
    t = clamped_knots(n_ctrl, degree)
    m = t.size  # n + d + 1 knots, n + d degree-0 intervals
    # inverse denominators per degree p = 1..d, for the n+d-p bases of degree p
    inv_left, inv_right = [], []
    for p in range(1, degree + 1):
        k = m - 1 - p  # number of degree-p bases
        i = np.arange(k)
        inv_left.append(_safe_inv(t[i + p] - t[i]))
        inv_right.append(_safe_inv(t[i + p + 1] - t[i + 1]))
    # derivative map L_p: degree p-1 vector (length m-p) -> degree p (length m-1-p),
    # (L_p v)_i = p (v_i / (t_{i+p} - t_i) - v_{i+1} / (t_{i+p+1} - t_{i+1}))
    lmap = {}
    for p in range(1, degree + 1):
        k = m - 1 - p
        mat = np.zeros((k, k + 1))
        i = np.arange(k)
        mat[i, i] = p * inv_left[p - 1]
        mat[i, i + 1] = -p * inv_right[p - 1]
        lmap[p] = mat
    # D^k N_d = L_d L_{d-1} ... L_{d-k+1} N_{d-k}
    dmaps = []
    for k in range(1, min(nderiv, degree) + 1):
        mat = np.eye(n_ctrl)
        for p in range(degree, degree - k, -1):
            mat = mat @ lmap[p]
        dmaps.append(mat)  # shape (n_ctrl, n_ctrl + k)
    return t, inv_left, inv_right, dmaps


def basis(
    s: Float[ArrayLike, "*b"], n_ctrl: int, degree: int, nderiv: int = 3
) -> Float[Array, "*b nd1 n_ctrl"]:
    """B-spline basis B_j^d(s) and its first ``nderiv`` s-derivatives (eq. 18).

    Args:
      s: path parameter, any batch shape; [0, 1] is the domain (s = 1 belongs to the last
        span; outside [0, 1] the end pieces are extrapolated).
      n_ctrl, degree: static number of control points and degree d.
      nderiv: static number of derivatives (derivatives above d are zero).

    Returns:
      ``(*b, nderiv + 1, n_ctrl)`` (nd1 = nderiv + 1): row k holds d^k B_j / ds^k.
    """
    t, inv_left, inv_right, dmaps = _tables(n_ctrl, degree, nderiv)
    s = jnp.asarray(s, dtype=jnp.float64)
    x = s[..., None]
    # span k with t_k <= s < t_{k+1}, clipped to the non-empty spans d .. n-1
    span = jnp.clip(jnp.searchsorted(t, s, side="right") - 1, degree, n_ctrl - 1)
    levels = [(span[..., None] == jnp.arange(t.size - 1)).astype(s.dtype)]  # degree 0
    for p in range(1, degree + 1):
        prev = levels[-1]
        k = t.size - 1 - p
        tl = t[:k]
        tr = t[p + 1 : p + 1 + k]
        cur = ((x - tl) * inv_left[p - 1] * prev[..., :k]
               + (tr - x) * inv_right[p - 1] * prev[..., 1:])
        levels.append(cur)
    rows = [levels[degree]]
    for k in range(1, nderiv + 1):
        if k <= degree:
            rows.append(jnp.einsum("ij,...j->...i", dmaps[k - 1], levels[degree - k]))
        else:
            rows.append(jnp.zeros_like(levels[degree]))
    return jnp.stack(rows, axis=-2)


def evaluate(
    ctrl: Float[ArrayLike, "n dim"], s: Float[ArrayLike, "*b"], degree: int, nderiv: int = 3
) -> Float[Array, "*b nd1 dim"]:
    """Value and s-derivatives of the spline sum_j B_j^d(s) ctrl_j (eq. 18).

    Args:
      ctrl: ``(n, dim)`` control points (p_j or o_j).
      s: path parameter, any batch shape.
      degree: static degree d.
      nderiv: static number of derivatives.

    Returns:
      ``(*b, nderiv + 1, dim)`` (nd1 = nderiv + 1): row k is d^k/ds^k of the curve.
      Differentiable in ``ctrl`` and ``s``.
    """
    ctrl = jnp.asarray(ctrl, dtype=jnp.float64)
    assert ctrl.ndim == 2, f"ctrl must be (n, dim), got shape {ctrl.shape}"
    B = basis(s, ctrl.shape[0], degree, nderiv)
    return B @ ctrl

"""Rigorous bounds of a plan's point rows between the nodes, from Bernstein hulls.

Between two nodes the motion is polynomial in time (piecewise-constant jerk): s(t), f_p(t)
are cubics, s_dot quadratic, s_ddot linear. The reduced form reads the path through the
quintic Hermite table of :func:`jaxgrasp.ocp.features.point_features` (q'(s) and the pad
wrench coefficients in [s_dot^2, s_ddot, 1, f_p]); on a time span where s(t) stays inside
one table piece each feature is that piece's quintic composed with the cubic s(t), a
polynomial in t of degree 15. So on such a span

* the joint-speed ratios q_i'(s) s_dot / qdot_max_i are polynomials (degree 17),
* the pad wrench components, and with them the normal-force, torsion and f_p rows, are
  polynomials (degree <= 19),
* a friction-cone row |f_T|/mu* -+ f_N is bounded above by the polynomial
  (x^2 + |f_T|^2) / (2 x mu*) -+ f_N for any x > 0 (AM-GM: |f_T| <= (x^2 + |f_T|^2)/(2x), equal
  at |f_T| = x; x is |f_T| at the span's middle), and also by the interval form
  sqrt(max f_Tx^2 + max f_Ty^2)/mu* - min(+-f_N); the smaller of the two is kept.

A polynomial on [0, 1] lies between the least and the largest of its Bernstein coefficients
(the convex-hull property), so each row's largest value on a span is bounded by the largest
Bernstein coefficient of its polynomial in the span's local time. Spans are the pieces of
each interval between the instants where s(t) crosses a table piece's end (the real roots of
cubics; where a root's rounding leaves a span touching two pieces, every piece it touches is
bounded and the largest kept, which is still an upper bound). Outside [0, 1] the features
are held at the end values, as the fine-grid check clips s. Spans whose bound is far above
their sampled value where it matters (a possible violation, or near the family's worst
value) are cut in parts, a few rounds (branch and bound); the bound stays valid at every round.

Floating point: every bound is raised by :data:`ROUNDING` times the row's magnitude (the same
polynomial pipeline run on absolute values of every coefficient, which bounds every partial
sum), above the rounding error of the few hundred operations behind one coefficient.

What this bounds is the tabulated model (the table's quintics), the model the reduced solver
constrains; the table's own error against the closed-form kinematics is not enclosed here
(:mod:`jaxgrasp.ocp.certify` reports it as sampled).
"""

from __future__ import annotations

import functools
from math import comb

import numpy as np

ROUNDING = 2.0**-43
"""Relative allowance for floating-point rounding, ~900 unit roundoffs (each Bernstein
coefficient is a sum of a few hundred products of the magnitudes it is raised by)."""

N_LOCAL = 8
"""Pad wrench components (:data:`jaxgrasp.model.friction.LOCAL_NAMES`)."""


# ---------------------------------------------------------------------------------------
# Polynomials on [0, 1] (coefficient arrays (..., degree + 1), lowest first)
# ---------------------------------------------------------------------------------------


@functools.cache
def bernstein_matrix(n: int) -> np.ndarray:
    """(n+1, n+1) map from monomial to Bernstein coefficients of degree n on [0, 1]:
    b_j = sum_{i <= j} C(j, i) / C(n, i) a_i (all weights in [0, 1])."""
    B = np.zeros((n + 1, n + 1))
    for j in range(n + 1):
        for i in range(j + 1):
            B[j, i] = comb(j, i) / comb(n, i)
    return B


def bernstein_range(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds of the polynomials ``a`` (..., n+1) over [0, 1]: the least and
    largest Bernstein coefficient (exact arithmetic; see :data:`ROUNDING` for floats)."""
    B = bernstein_matrix(a.shape[-1] - 1)
    # a 2-D product goes to BLAS, whose threads cost ~30x the product here (OpenBLAS, 2 cores);
    # einsum's own loop does not, nor does matmul's over a stack
    b = np.einsum("...i,ji->...j", a, B) if a.ndim <= 2 else a @ B.T
    return np.asarray(b.min(-1)), np.asarray(b.max(-1))


def polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of broadcastable polynomial arrays ``a`` (..., p+1) and ``b`` (..., q+1)."""
    if a.shape[-1] > b.shape[-1]:     # loop over the shorter factor
        a, b = b, a
    p, q = a.shape[-1], b.shape[-1]
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    out = np.zeros(shape + (p + q - 1,))
    for i in range(p):
        out[..., i:i + q] += a[..., i:i + 1] * b
    return out


def polyadd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum of broadcastable polynomial arrays of any degrees."""
    n = max(a.shape[-1], b.shape[-1])
    out = np.zeros(np.broadcast_shapes(a.shape[:-1], b.shape[:-1]) + (n,))
    out[..., :a.shape[-1]] += a
    out[..., :b.shape[-1]] += b
    return out


def polyval(a: np.ndarray, x):
    """The polynomials ``a`` (..., n+1) at x (broadcast against a's leading axes)."""
    out = a[..., -1]
    for k in range(a.shape[-1] - 2, -1, -1):
        out = out * x + a[..., k]
    return out


def compose(c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """c(t(sigma)) for c (T, m, d+1) polynomials in t and t (T, q+1) a polynomial in sigma;
    returns (T, m, d q + 1): the powers of t formed once, then one contraction for all m."""
    powers = [np.ones(t.shape[:-1] + (1,))]
    for _ in range(c.shape[-1] - 1):
        powers.append(polymul(powers[-1], t))
    n = powers[-1].shape[-1]
    stack = np.stack([polyadd(p, np.zeros(p.shape[:-1] + (n,))) for p in powers], -2)   # (T, d+1, n)
    return np.einsum("tmk,tkd->tmd", c, stack)


# ---------------------------------------------------------------------------------------
# The motion on a span
# ---------------------------------------------------------------------------------------


def motion_polys(x6: np.ndarray, jerk: np.ndarray, a: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """The motion on spans [a, a + w] of their intervals as polynomials in the local time
    sigma in [0, 1] (tau = a + w sigma): x6 (T, 6) the interval's start state
    [s, f_p, s_dot, fp_dot, s_ddot, fp_ddot], jerk (T, 2), a, w (T,). Returns s, f_p (T, 4),
    s_dot (T, 3), s_ddot (T, 2), all from the Taylor expansion of the cubics at a."""
    out = {}
    for name, i in (("s", 0), ("f_p", 1)):
        p0, p1, p2, j = x6[:, i], x6[:, 2 + i], x6[:, 4 + i], jerk[:, i]
        v0 = p0 + a * (p1 + a * (p2 / 2 + a * j / 6))
        v1 = p1 + a * (p2 + a * j / 2)
        v2 = p2 + a * j
        out[name] = np.stack([v0, v1 * w, v2 * w**2 / 2, j * w**3 / 6], -1)
        if name == "s":
            out["s_dot"] = np.stack([v1, v2 * w, j * w**2 / 2], -1)
            out["s_ddot"] = np.stack([v2, j * w], -1)
    return out


def feature_polys(table: np.ndarray, pieces: int, piece: np.ndarray, s_poly: np.ndarray,
                  magnitude: bool = False) -> np.ndarray:
    """(T, m, 16) the table's features along s_poly (T, 4) on spans assigned to ``piece`` (T,)
    in -1..pieces: -1 and ``pieces`` hold the end values (s below 0, at or above 1).
    ``magnitude``: the same composition of the absolute values of every coefficient."""
    K = pieces
    inner = np.clip(piece, 0, K - 1)
    c = np.transpose(table[inner], (0, 2, 1))                    # (T, m, 6) in the piece's t
    t_loc = s_poly * K
    t_loc[:, 0] -= inner
    below, above = piece < 0, piece >= K
    end = np.zeros_like(t_loc)
    end[above, 0] = 1.0
    t_loc = np.where((below | above)[:, None], end, t_loc)
    if magnitude:   # as a constant: every term's magnitude on [0, 1] (see bound_spans)
        c, t_loc = np.abs(c), np.abs(t_loc).sum(-1, keepdims=True)
    return compose(c, t_loc)


def row_polys(F: np.ndarray, mo: dict[str, np.ndarray], qdot_max: np.ndarray) -> dict[str, np.ndarray]:
    """The polynomials the rows are made of, from the features F (T, 44, d+1) and the motion:
    ``ratio`` (T, 12, .) q_i'(s) s_dot / qdot_max_i, ``local`` (T, 8, .) the pad wrench
    components (:data:`jaxgrasp.model.friction.LOCAL_NAMES`), ``f_p`` (T, 1, 4)."""
    sd = mo["s_dot"]
    basis = [polymul(sd, sd), mo["s_ddot"], np.ones(sd.shape[:-1] + (1,)), mo["f_p"]]
    ratio = polymul(F[:, :12], sd[:, None, :]) / np.concatenate([qdot_max, qdot_max])[:, None]
    coef = F[:, 12:].reshape(F.shape[0], N_LOCAL, 4, -1)
    local = np.zeros(coef.shape[:2] + (1,))
    for b in range(4):
        local = polyadd(local, polymul(coef[:, :, b], basis[b][:, None, :]))
    return {"ratio": ratio, "local": local, "f_p": mo["f_p"][:, None, :]}


# ---------------------------------------------------------------------------------------
# Row bounds on spans
# ---------------------------------------------------------------------------------------

N_ROWS = 10 + 24
"""Point rows bounded: the ten no-slip rows of :data:`jaxgrasp.model.friction.NO_SLIP_NAMES`
(N), then the joint-speed rows q_dot/qdot_max - 1 (12) and -q_dot/qdot_max - 1 (12), the
order of the OCP's point rows."""

SAMPLE_SIGMA = np.array([0.0, 0.5, 1.0])
"""Local instants of a span where the rows' values (not bounds) are taken, for refinement."""


def _linear_rows(mu_c: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the no-slip rows that are affine in the 8 pad components and f_p: rows
    0, 1, 4-9 as A @ [local (8), f_p] + b (the cone rows 2, 3 are zero here)."""
    _, c, fp_min, fp_max = mu_c
    A = np.zeros((10, 9))
    b = np.zeros(10)
    A[0, 2] = -1.0
    A[1, 5] = 1.0
    A[4, 6], A[4, 2] = 1.0 / c, -1.0
    A[5, 6], A[5, 2] = -1.0 / c, -1.0
    A[6, 7], A[6, 5] = 1.0 / c, 1.0
    A[7, 7], A[7, 5] = -1.0 / c, 1.0
    A[8, 8], b[8] = -1.0, fp_min
    A[9, 8], b[9] = 1.0, -fp_max
    return A, b


def _upper(p: np.ndarray, mag: np.ndarray):
    """Largest Bernstein coefficient of p plus the rounding allowance of its magnitude."""
    return bernstein_range(p)[1] + ROUNDING * np.abs(mag).sum(-1)


def _cone_upper(fx, fy, fn, mx, my, mn, mu: float):
    """Upper bound on [0, 1] of |(fx, fy)|/mu + fn, each (T, d+1), with magnitudes m*: the
    smaller of the AM-GM polynomial bound and the interval bound (see the module docstring)."""
    xm = np.hypot(polyval(fx, 0.5), polyval(fy, 0.5))
    x0 = np.maximum(xm, 1e-300)[:, None]
    sq = polyadd(polymul(fx, fx), polymul(fy, fy))
    sqm = polyadd(polymul(mx, mx), polymul(my, my))
    x2 = (x0 ** 2) * np.eye(1, sq.shape[-1])
    amgm = polyadd((sq + x2) / (2 * x0 * mu), fn)
    amgm_m = (sqm.sum(-1, keepdims=True) + x0**2) / (2 * x0 * mu) + np.abs(mn).sum(-1, keepdims=True)
    ub1 = np.where(xm > 0, _upper(amgm, amgm_m), np.inf)
    (xlo, xhi), (ylo, yhi) = bernstein_range(fx), bernstein_range(fy)
    big = np.maximum(xlo**2, xhi**2) + np.maximum(ylo**2, yhi**2)
    tail = ROUNDING * (np.abs(mx).sum(-1) + np.abs(my).sum(-1) + np.abs(mn).sum(-1) * mu)
    ub2 = (np.sqrt(big) + tail) / mu + bernstein_range(fn)[1] + ROUNDING * np.abs(mn).sum(-1)
    return np.minimum(ub1, ub2)


def rows_upper(P: dict[str, np.ndarray], Pm: dict[str, np.ndarray], mu_c) -> np.ndarray:
    """(T, 34) upper bounds of the point rows on each span from the polynomials of
    :func:`row_polys` (``P``) and their magnitudes (``Pm``, the same pipeline on |.|);
    ``mu_c`` = (mu*, torsion coefficient c, fp_min, fp_max)."""
    mu = mu_c[0]
    A, b = _linear_rows(mu_c)
    ins = np.concatenate([P["local"], polyadd(np.zeros_like(P["local"][:, :1]), P["f_p"])], 1)
    insm = np.concatenate([Pm["local"], polyadd(np.zeros_like(Pm["local"][:, :1]), Pm["f_p"])], 1)
    lin = np.einsum("rj,tjd->trd", A, ins)
    lin[:, :, 0] += b
    linm = np.einsum("rj,tjd->trd", np.abs(A), insm)
    linm[:, :, 0] += np.abs(b)
    ub = _upper(lin, linm)
    L, Lm = P["local"], Pm["local"]
    ub[:, 2] = _cone_upper(L[:, 0], L[:, 1], -L[:, 2], Lm[:, 0], Lm[:, 1], Lm[:, 2], mu)
    ub[:, 3] = _cone_upper(L[:, 3], L[:, 4], L[:, 5], Lm[:, 3], Lm[:, 4], Lm[:, 5], mu)
    r, rm = P["ratio"], Pm["ratio"]
    lo, hi = bernstein_range(r)
    tail = ROUNDING * np.abs(rm).sum(-1)
    return np.concatenate([ub, hi + tail - 1.0, -lo + tail - 1.0], -1)


def rows_at(P: dict[str, np.ndarray], sigma: np.ndarray, mu_c) -> np.ndarray:
    """(T, S, 34) the rows' values (exact norms) at local instants ``sigma`` (S,) of each span."""
    mu, c, fp_min, fp_max = mu_c
    loc = polyval(P["local"][:, None], sigma[None, :, None])          # (T, S, 8)
    fp = polyval(P["f_p"][:, None, 0], sigma[None, :])                 # (T, S)
    r = polyval(P["ratio"][:, None], sigma[None, :, None])             # (T, S, 12)
    fl, fr, tl, tr = loc[..., 0:3], loc[..., 3:6], loc[..., 6], loc[..., 7]
    ns = np.stack([-fl[..., 2], fr[..., 2], np.hypot(fl[..., 0], fl[..., 1]) / mu - fl[..., 2],
                   np.hypot(fr[..., 0], fr[..., 1]) / mu + fr[..., 2], tl / c - fl[..., 2], -tl / c - fl[..., 2],
                   tr / c + fr[..., 2], -tr / c + fr[..., 2], fp_min - fp, fp - fp_max], -1)
    return np.concatenate([ns, r - 1.0, -r - 1.0], -1)


# ---------------------------------------------------------------------------------------
# Spans of a plan and the branch and bound
# ---------------------------------------------------------------------------------------


def _unit_roots(c: np.ndarray) -> np.ndarray:
    """(M, 3) the real roots in (0, 1) of the cubics c (M, 4) (lowest coefficient first), NaN
    where fewer: batched companion eigenvalues, np.roots for a vanishing leading coefficient."""
    out = np.full((len(c), 3), np.nan)
    cubic = c[:, 3] != 0.0
    if cubic.any():
        m = c[cubic] / c[cubic, 3:4]
        comp = np.zeros((len(m), 3, 3))
        comp[:, 0, :] = -m[:, 2::-1]
        comp[:, 1, 0] = comp[:, 2, 1] = 1.0
        out[cubic] = _real_unit(np.linalg.eigvals(comp))
    for i in np.flatnonzero(~cubic):
        r = np.roots(c[i, ::-1])
        out[i, :len(r)] = _real_unit(r[None])[0]
    return out


def _real_unit(r: np.ndarray) -> np.ndarray:
    """The entries of r (M, n) that are real and in (0, 1), NaN for the others."""
    real = np.abs(r.imag) <= 1e-9 * (1.0 + np.abs(r.real))
    x = r.real
    return np.where(real & (x > 0.0) & (x < 1.0), x, np.nan)


def plan_spans(t_e: float, x: np.ndarray, u: np.ndarray, pieces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(interval, start, end) of the spans of each interval between the instants where s(t)
    crosses j / pieces (j = 0..pieces: the table's piece ends and the ends of [0, 1])."""
    N = u.shape[0]
    h = t_e / N
    mo = motion_polys(x[:-1, :6], u, np.zeros(N), np.full(N, h))
    lo, hi = bernstein_range(mo["s"])
    j0 = np.clip(np.floor(lo * pieces), 0, pieces).astype(int)
    j1 = np.clip(np.ceil(hi * pieces), 0, pieces).astype(int)
    count = np.maximum(j1 - j0 + 1, 0)
    ks = np.repeat(np.arange(N), count)
    js = j0[ks] + np.arange(len(ks)) - np.repeat(np.cumsum(count) - count, count)
    c = mo["s"][ks].copy()
    c[:, 0] -= js / pieces
    roots = _unit_roots(c)                                            # local sigma in (0, 1)
    kk = np.concatenate([np.arange(N), np.arange(N), np.repeat(ks, 3)])
    sig = np.concatenate([np.zeros(N), np.ones(N), roots.reshape(-1)])
    keep = ~np.isnan(sig)
    kk, sig = kk[keep], sig[keep]
    order = np.lexsort((sig, kk))
    kk, sig = kk[order], sig[order]
    new = np.concatenate([[True], (kk[1:] != kk[:-1]) | (sig[1:] != sig[:-1])])
    kk, sig = kk[new], sig[new]
    inner = kk[1:] == kk[:-1]                                          # consecutive cuts of one interval
    return kk[:-1][inner], h * sig[:-1][inner], h * sig[1:][inner]


def span_pieces(x: np.ndarray, u: np.ndarray, k, a, b, pieces: int):
    """The spans repeated once per table piece their s-range touches: (k, a, b, piece, the
    index of the span each row repeats)."""
    mo = motion_polys(x[k, :6], u[k], a, b - a)
    lo, hi = bernstein_range(mo["s"])
    p_lo = np.clip(np.floor(lo * pieces), -1, pieces).astype(int)
    p_hi = np.clip(np.floor(hi * pieces), -1, pieces).astype(int)
    reps = p_hi - p_lo + 1
    idx = np.repeat(np.arange(len(k)), reps)
    offs = np.arange(len(idx)) - np.repeat(np.cumsum(reps) - reps, reps)
    return k[idx], a[idx], b[idx], p_lo[idx] + offs, idx


def bound_spans(table, pieces: int, x, u, k, a, b, piece, qdot_max, mu_c) -> tuple[np.ndarray, np.ndarray]:
    """(upper bounds (T, 34), values at :data:`SAMPLE_SIGMA` (T, S, 34)) of the rows on the
    spans, a value -inf where the instant's s lies outside the span's piece."""
    w = b - a
    mo = motion_polys(x[k, :6], u[k], a, w)
    # magnitudes as constants: on [0, 1] a polynomial of nonnegative coefficients is at most
    # their sum, and sums and products of such sums bound those of the polynomials, so the
    # pipeline on the sums of |coefficients| bounds every partial sum behind a coefficient
    mom = {n: np.abs(v).sum(-1, keepdims=True) for n, v in motion_polys(np.abs(x[k, :6]), np.abs(u[k]), a, w).items()}
    F = feature_polys(table, pieces, piece, mo["s"])
    Fm = feature_polys(table, pieces, piece, mo["s"], magnitude=True)
    P = row_polys(F, mo, qdot_max)
    Pm = row_polys(Fm, mom, np.abs(qdot_max))
    vals = rows_at(P, SAMPLE_SIGMA, mu_c)
    # a value counts only where the span's piece is the one the table reads there
    s_at = polyval(mo["s"][:, None], SAMPLE_SIGMA[None, :])
    own = np.where(s_at >= 1.0, pieces, np.clip(np.floor(s_at * pieces), -1, pieces - 1)) == piece[:, None]
    return rows_upper(P, Pm, mu_c), np.where(own[..., None], vals, -np.inf)


SPLIT = 4
"""Parts a loose span is cut into per round: a Bernstein hull's excess shrinks with the square
of the width, so quartering gains 16x a round (halving took twice the rounds, each with the
same fixed cost)."""

REL_GAP = 1e-4
"""A family's bound may stay this fraction of its worst sampled value above it (or ``gap``,
whichever is larger) before the spans near it are cut: the certified worst value is tight to a
factor 1 + 1e-4 (what decides certification, a bound above the tolerance, is cut to ``gap``)."""

EXCESS_REL = 0.05
"""A row certainly above its tolerance on a span (its sampled value is) needs its bound only to
this fraction: the tightening backs off by 1.5x the excess anyway."""

FAMILY_ROWS: dict[str, tuple[int, ...]] = {
    "normal_force": (0, 1), "friction_cone": (2, 3), "torsion": (4, 5, 6, 7), "fp_bounds": (8, 9),
    "joint_speed": tuple(range(10, N_ROWS)),
}
"""The rows of each constraint family (the fine-grid check's groups)."""


def family_of_rows() -> np.ndarray:
    """(34,) the index of each row's family in :data:`FAMILY_ROWS`."""
    out = np.zeros(N_ROWS, int)
    for f, rows in enumerate(FAMILY_ROWS.values()):
        out[list(rows)] = f
    return out


def enclose(table, pieces: int, t_e: float, x, u, qdot_max, mu_c, tol, gap, rounds: int = 10) -> dict:
    """Certified upper bounds of every point row over every interval of a plan.

    ``table`` (R, 6, 44) / ``pieces``: the reduced form's feature table; ``x`` (N+1, >=6),
    ``u`` (N, 2), ``t_e``: the plan in SI units; ``mu_c`` (mu*, c, fp_min, fp_max); ``tol``,
    ``gap`` (34,): a span is cut while a row's bound there is above ``tol`` (a possible
    violation) or above its family's largest sampled value (by more than ``gap`` and
    :data:`REL_GAP` of it), and more than ``gap`` above the row's largest sampled value on the span (cut in :data:`SPLIT` parts, at most ``rounds`` times).

    Returns ``upper`` (N, 34) the bound of each row on each interval, ``sampled`` (N, 34) the
    largest value found at the spans' sample instants (a lower bound of the same maximum),
    ``spans`` the final number of spans and ``rounds`` the rounds of cuts done.
    """
    table, x, u = np.asarray(table, float), np.asarray(x, float), np.asarray(u, float)
    N = u.shape[0]
    fam = family_of_rows()
    k, a, b = plan_spans(float(t_e), x, u, pieces)
    done_k, done_ub, done_lb = [], [], []
    used = 0
    for r in range(rounds + 1):
        n_span = len(k)
        k, a, b, piece, src = span_pieces(x, u, k, a, b, pieces)
        ub, vals = bound_spans(table, pieces, x, u, k, a, b, piece, qdot_max, mu_c)
        lb = vals.max(1)
        fam_lb = np.full(len(FAMILY_ROWS), -np.inf)
        for arr in done_lb + [lb]:
            np.maximum.at(fam_lb, fam, arr.max(0))
        loose = ub - lb > gap
        split = np.zeros(n_span, bool)
        if r < rounds:   # a span is cut (for every piece it touches) when any of its copies is loose
            near_worst = ub > fam_lb[fam] + np.maximum(gap, REL_GAP * np.abs(fam_lb[fam]))
            # above the tolerance: cut until decided, and a certain violation until its excess is
            # known to EXCESS_REL (what tightening backs off by)
            open_ = (ub > tol) & ((lb <= tol) | (ub - lb > EXCESS_REL * ub))
            np.logical_or.at(split, src, np.any(loose & (open_ | near_worst), 1))
        keep = ~split[src]
        done_k.append(k[keep])
        done_ub.append(ub[keep])
        done_lb.append(lb[keep])
        if not split.any():
            break
        used += 1
        first = np.unique(src, return_index=True)[1]          # one copy of each span
        ks, as_, bs = k[first][split], a[first][split], b[first][split]
        cut = as_[None, :] + (bs - as_)[None, :] * (np.arange(SPLIT + 1) / SPLIT)[:, None]
        cut[-1] = bs                                           # the parts cover the span exactly
        k, a, b = np.tile(ks, SPLIT), cut[:-1].reshape(-1), cut[1:].reshape(-1)
    kk, UB, LB = np.concatenate(done_k), np.concatenate(done_ub), np.concatenate(done_lb)
    upper = np.full((N, N_ROWS), -np.inf)
    sampled = np.full((N, N_ROWS), -np.inf)
    np.maximum.at(upper, kk, UB)
    np.maximum.at(sampled, kk, LB)
    return {"upper": upper, "sampled": sampled, "spans": len(kk), "rounds": used}

"""Uncertainty sets of a robust plan: the intervals, their realisations and the contact rows
imposed for all of them at once.

A :class:`RobustSpec` is a box of absolute intervals of the numeric scenario fields in
:data:`ROBUST_FIELDS` (named as the sweep names them: ``mu``, ``mass``, ``com_offset.0``,
``com_offset.1``, ``pad_radius``). A robust plan shares one motion s(t) and one f_p(t) and
meets the no-slip rows of :mod:`jaxgrasp.model.friction` at every *realisation* of the set.

What is exact and what is sampled
---------------------------------
For a fixed motion and f_p, the contact rows depend on the set's fields as follows
(docs/model.md; {r_BE}_l = [e_x, e_y, -+w/2], f_p along z_l, Theta proportional to m):

* the tangential forces and the net torque are proportional to m; the normal forces are
  m a_N +- f_p; the contact torques are t_N = m (tau - e_x a_y + e_y a_x) (:func:`realise_local`);
* so for fixed (mu, R) every row is **affine** in m at fixed COM, affine in (e_x, e_y) at fixed
  m (the eps-smoothed cone row is convex in m and free of e): the maximum of each row over
  the box [m_lo, m_hi] x [e_x] x [e_y] lies at one of its vertices, **exactly**;
* the cone rows |f_T|/mu* - f_N and the torsion pairs (max is |t_N|/c - f_N) decrease with mu
  and with the pad radius: the worst case is mu_lo, R_lo, **exactly**.

Hence :func:`worst_vertices` (mu_lo, R_lo and the 2^k corners of the mass and COM intervals
that are not degenerate) bound the whole set, with no sampling. This is exact for the model,
in which a realisation's COM offset moves the contact points relative to the COM on the
planned COM path (the sweep's convention); for a rotating path the pads then move by R(s) de
against the robot's planned pad motion, a second-order term the model leaves out (for the
translational paths 3D1, 3D2 the two coincide). The joint-speed, jerk and f_p-bound rows are
the nominal ones (they do not depend on the set). Every robust plan is re-checked on the fine
grid at all 2^k corners of the whole set (mu_hi and R_hi included) and at seeded random
draws (:mod:`jaxgrasp.planning.robust`), independently of this argument.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.model import friction
from jaxgrasp.model.scenario import Scenario

ROBUST_FIELDS: tuple[str, ...] = ("mu", "mass", "com_offset.0", "com_offset.1", "pad_radius")
"""Scenario fields an uncertainty set may span (the sweep's names)."""

_WORST_LOW = ("mu", "pad_radius")
"""Fields whose lower end is the worst case for every row (the rows decrease with them)."""


class RobustError(ValueError):
    """A malformed uncertainty set (one line naming the field and the value)."""


@dataclasses.dataclass(frozen=True)
class RobustSpec:
    """A box of absolute intervals of scenario fields (host values, validated)."""

    intervals: tuple[tuple[str, float, float], ...]
    """(field, lo, hi) per spanned field of :data:`ROBUST_FIELDS`, in the order given; lo <= hi."""

    def interval(self, key: str, scn: Scenario) -> tuple[float, float]:
        """(lo, hi) of ``key``: its interval, or the scenario's value twice when not spanned."""
        for k, lo, hi in self.intervals:
            if k == key:
                return lo, hi
        v = _field_value(scn, key)
        return v, v

    def to_json(self) -> dict[str, list[float]]:
        return {k: [lo, hi] for k, lo, hi in self.intervals}


def finite_number(text: str, where: str, error: type[Exception] = ValueError) -> float:
    """``float(text)``, or ``error`` naming ``where`` when the text is not a finite number
    (the sweep's and ``--robust``'s command-line values)."""
    try:
        x = float(text)
    except ValueError:
        raise error(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise error(f"{where}: non-finite value {text!r}")
    return x


def _field_value(scn: Scenario, key: str) -> float:
    field, _, idx = key.partition(".")
    a = np.asarray(getattr(scn, field), dtype=float)
    return float(a[int(idx)] if idx else a)


def parse_spec(items: list[str] | tuple[str, ...], scn: Scenario) -> RobustSpec:
    """``KEY=LO:HI`` (or ``KEY=V``, a degenerate interval) items into a validated spec."""
    from jaxgrasp.model.scenario import NUMERIC_FIELDS

    out: list[tuple[str, float, float]] = []
    for item in items:
        if "=" not in item:
            raise RobustError(f"--robust {item}: expected KEY=LO:HI (keys: {', '.join(ROBUST_FIELDS)})")
        key, text = item.split("=", 1)
        if key not in ROBUST_FIELDS:
            what = ("a numeric field an uncertainty set cannot span" if key.split(".")[0] in NUMERIC_FIELDS
                    else "not a numeric scenario field")
            raise RobustError(f"--robust {key}={text}: {key!r} is {what} (robust fields: {', '.join(ROBUST_FIELDS)})")
        if any(k == key for k, _, _ in out):
            raise RobustError(f"--robust {key}={text}: {key} given twice")
        parts = text.split(":")
        if len(parts) > 2 or not all(parts):
            raise RobustError(f"--robust {key}={text}: expected LO:HI or one value")
        lo = finite_number(parts[0], f"--robust {key}={text}", RobustError)
        hi = finite_number(parts[-1], f"--robust {key}={text}", RobustError)
        if lo > hi:
            raise RobustError(f"--robust {key}={text}: lo = {lo:g} > hi = {hi:g}")
        out.append((key, lo, hi))
    return validate(RobustSpec(tuple(out)), scn)


def validate(spec: RobustSpec, scn: Scenario) -> RobustSpec:
    """The spec itself, or a RobustError naming the field and the value it rejects."""
    for key, lo, hi in spec.intervals:
        if key not in ROBUST_FIELDS:
            raise RobustError(f"robust {key}: not a robust field (robust fields: {', '.join(ROBUST_FIELDS)})")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise RobustError(f"robust {key} = [{lo}, {hi}]: non-finite bound")
        if lo > hi:
            raise RobustError(f"robust {key} = [{lo:g}, {hi:g}]: lo > hi")
        if key in ("mu", "mass", "pad_radius") and lo <= 0:
            raise RobustError(f"robust {key} = [{lo:g}, {hi:g}]: {key} must be > 0 (lo = {lo:g})")
    half = 0.5 * float(min(np.asarray(scn.size)[1], np.asarray(scn.size)[2]))
    ex, ey = spec.interval("com_offset.0", scn), spec.interval("com_offset.1", scn)
    for a, b in itertools.product(ex, ey):
        if math.hypot(a, b) >= half:
            raise RobustError(f"robust com_offset = [{a:g}, {b:g}] (a corner of the set): the contact centre "
                              f"must lie on the box face (|offset| < {half:g} m)")
    return spec


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RobustSet:
    """Realisations of an uncertainty set, stacked along a leading axis of static length R."""

    mu: Float[Array, "*b R"]
    """raw friction coefficient of each realisation."""
    mass: Float[Array, "*b R"]
    """kg, box mass of each realisation."""
    com_offset: Float[Array, "*b R 2"]
    """m, [e_x, e_y] of each realisation (F_l)."""
    pad_radius: Float[Array, "*b R"]
    """m, pad radius of each realisation."""

    @property
    def count(self) -> int:
        return int(self.mu.shape[-1])


def _stack(rows: list[dict[str, float]], scn: Scenario) -> RobustSet:
    f = lambda k: jnp.asarray([r[k] for r in rows], dtype=jnp.float64)  # noqa: E731
    return RobustSet(mu=f("mu"), mass=f("mass"),
                     com_offset=jnp.stack([f("com_offset.0"), f("com_offset.1")], -1), pad_radius=f("pad_radius"))


def _corners(spec: RobustSpec, scn: Scenario, keys: tuple[str, ...]) -> list[dict[str, float]]:
    """Every corner of the box (degenerate intervals give one value), lexicographic in ``keys``."""
    axes = [sorted({*spec.interval(k, scn)}) for k in keys]
    return [dict(zip(keys, c)) for c in itertools.product(*axes)]


def vertices(spec: RobustSpec, scn: Scenario) -> list[dict[str, float]]:
    """The distinct corners of the whole set (2^k for k non-degenerate intervals)."""
    return _corners(spec, scn, ROBUST_FIELDS)


def worst_vertices(spec: RobustSpec, scn: Scenario) -> list[dict[str, float]]:
    """The corners that bound every contact row over the set (module docstring): mu_lo, R_lo
    and the corners of the mass and COM intervals."""
    out = _corners(spec, scn, ROBUST_FIELDS)
    low = {k: spec.interval(k, scn)[0] for k in _WORST_LOW}
    return [c for c in out if all(c[k] == v for k, v in low.items())]


def draws(spec: RobustSpec, scn: Scenario, n: int, seed: int = 0) -> list[dict[str, float]]:
    """``n`` realisations drawn uniformly from the box (numpy's default_rng(seed))."""
    rng = np.random.default_rng(seed)
    cols = {k: rng.uniform(*spec.interval(k, scn), size=n) for k in ROBUST_FIELDS}
    return [{k: float(cols[k][i]) for k in ROBUST_FIELDS} for i in range(n)]


def as_set(rows: list[dict[str, float]], scn: Scenario) -> RobustSet:
    """Realisations as a stacked :class:`RobustSet`."""
    return _stack(rows, scn)


def label(row: dict[str, float]) -> str:
    """One-line name of a realisation, e.g. ``mu=0.4 mass=2.22 com_offset=[0.02, 0]``."""
    return (f"mu={row['mu']:.6g} mass={row['mass']:.6g} com_offset=[{row['com_offset.0']:.6g}, "
            f"{row['com_offset.1']:.6g}] pad_radius={row['pad_radius']:.6g}")


def centre(spec: RobustSpec, scn: Scenario) -> Scenario:
    """``scn`` at the centre of the set's intervals (fields the set leaves alone keep their
    values; the IK branches are not re-resolved: :func:`jaxgrasp.model.arms.resolve_ik`)."""
    mid = {k: 0.5 * (lo + hi) for k, lo, hi in spec.intervals}
    com = np.asarray(scn.com_offset, dtype=float).copy()
    for i in range(2):
        com[i] = mid.get(f"com_offset.{i}", com[i])
    return scn.replace(mu=mid.get("mu", float(scn.mu)), mass=mid.get("mass", float(scn.mass)),
                       com_offset=com, pad_radius=mid.get("pad_radius", float(scn.pad_radius)))


def anchor(spec: RobustSpec, scn: Scenario) -> Scenario:
    """The scenario the robust problem is scaled, guessed and tabulated for: mu_lo, R_lo, the
    heaviest mass (the largest static requirement) and the nominal COM where the set holds it
    (so the robot's pad path, its IK and its joint speeds stay the nominal scenario's), else the
    centre of the COM box (IK re-resolved): the anchor always lies in the set."""
    changes: dict[str, object] = dict(mu=spec.interval("mu", scn)[0], pad_radius=spec.interval("pad_radius", scn)[0],
                                      mass=spec.interval("mass", scn)[1])
    com = np.asarray(scn.com_offset, dtype=float).copy()
    moved = False
    for i in range(2):
        lo, hi = spec.interval(f"com_offset.{i}", scn)
        if not lo <= com[i] <= hi:
            com[i], moved = 0.5 * (lo + hi), True
    out = scn.replace(**changes)
    if moved:
        from jaxgrasp.model.arms import resolve_ik

        out = resolve_ik(out.replace(com_offset=com))
    return out


def realise(scn: Scenario, rs: RobustSet) -> Scenario:
    """The scenarios of the realisations, stacked along a leading axis R (vmappable)."""
    def one(mu, m, e, r):
        return dataclasses.replace(scn, mu=mu, mass=m, com_offset=e, pad_radius=r)

    return jax.vmap(one)(rs.mu, rs.mass, rs.com_offset, rs.pad_radius)


def realise_local(scn: Scenario, local: Float[Array, "*#b 8"], f_p, mass, com_offset) -> Float[Array, "*#b 8"]:
    """The pad wrench components (:data:`friction.LOCAL_NAMES`) of a realisation of mass
    ``mass`` and COM ``com_offset`` from those of ``scn``: everything but f_p's share scales
    with m, and t_N = tau - e_x f_y + e_y f_x per pad (r_BE x f along z_l)."""
    f_p = jnp.asarray(f_p, dtype=jnp.float64)
    k = mass / scn.mass
    de = com_offset - scn.com_offset
    flx, fly, flN, frx, fry, frN, tlN, trN = (local[..., i] for i in range(8))
    rows = [flx, fly, flN - f_p, frx, fry, frN + f_p,
            tlN - de[..., 0] * fly + de[..., 1] * flx, trN - de[..., 0] * fry + de[..., 1] * frx]
    scaled = k * jnp.stack(rows, -1)
    return scaled.at[..., 2].add(f_p).at[..., 5].add(-f_p)


def contact_rows(scn: Scenario, rs: RobustSet, local: Float[Array, "8"], f_p, eps: float) -> Float[Array, "m"]:
    """The robust point rows (N, <= 0 when met): the eight contact rows of each realisation
    (realisation-major), then the f_p bounds once (they do not depend on the set)."""
    def one(mu, m, e, r):
        sc = dataclasses.replace(scn, mu=mu, pad_radius=r)
        return friction.no_slip_from_local(sc, realise_local(scn, local, f_p, m, e), f_p, eps)

    rows = jax.vmap(one)(rs.mu, rs.mass, rs.com_offset, rs.pad_radius)          # (R, 10)
    return jnp.concatenate([rows[:, : friction.N_SLIP].reshape(-1), rows[0, friction.N_SLIP:]])


def contact_rows_direct(scn: Scenario, rs: RobustSet, s, s_dot, s_ddot, f_p, eps: float) -> Float[Array, "m"]:
    """:func:`contact_rows` from the model itself (each realisation's scenario through
    :func:`friction.no_slip_constraints`), without the local coefficients: the reference the
    tabulated route is checked against."""
    rows = jax.vmap(lambda sc: friction.no_slip_constraints(sc, s, s_dot, s_ddot, f_p, eps=eps))(realise(scn, rs))
    return jnp.concatenate([rows[:, : friction.N_SLIP].reshape(-1), rows[0, friction.N_SLIP:]])


__all__ = ["ROBUST_FIELDS", "RobustError", "RobustSet", "RobustSpec", "anchor", "as_set", "contact_rows",
           "contact_rows_direct", "draws", "label", "parse_spec", "realise", "realise_local", "validate",
           "vertices", "worst_vertices"]

"""The certificate of a plan: a proven upper bound of every point-constraint family over the
whole motion, not only at sampled instants.

:func:`certify_plan` builds the reduced form's feature table of the plan's scenario (q'(s)
and the pad wrench coefficients, :func:`jaxgrasp.ocp.features.feature_table`) and encloses
every point row on every interval (:func:`jaxgrasp.ocp.enclosure.enclose`): the joint-speed
rows q_dot/qdot_max - 1 (from q'(s) s_dot, the quantity the fine-grid check samples, for
either formulation), the no-slip rows with exact norms (no eps smoothing) and the f_p
bounds. The :class:`Certificate` holds per family the bound, the margin (-bound: what is
left to the limit) and the interval where it is tightest, beside the fine grid's sampled
worst value; a plan is *certified* when every family's bound is within :data:`TOLERANCE`
(the solver's own primal tolerance, in the rows' units, with room to spare).

What is proven and what is not: the bound is rigorous for the tabulated model, the one the
reduced solver constrains (floating-point rounding through an allowance on each coefficient's
magnitude, :data:`jaxgrasp.ocp.enclosure.ROUNDING`, not directed rounding). For a full-form
plan the joint speeds bounded are the IK path's q'(s) s_dot, as the fine-grid check samples
them, not J(q)^-1 xi along the plan's integrated joint states (which follow the IK path to the
``joint_path`` violation the check reports). The table's error against the closed-form IK and path geometry is
not enclosed (that would need an enclosure of the IK's trigonometric closed form); it is
reported as ``table_gap``, the largest difference of each family's rows between the table
and the exact kinematics at the fine grid's instants (~1e-10 on the bundled paths, six
orders below the tolerances of the fine-grid check).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import numpy as np

from jaxgrasp.ocp import enclosure
from jaxgrasp.ocp.enclosure import FAMILY_ROWS, N_ROWS

TOLERANCE = {"normal_force": 1e-6, "friction_cone": 1e-6, "torsion": 1e-6, "fp_bounds": 1e-6,
             "joint_speed": 1e-7}
"""Largest certified row value (N; joint speed: fraction of qdot_max) that still counts as
within its limit: ~5x the solver's primal tolerance (1e-8 of the force scale, ~25 N, and of
qdot_max), so that a converged plan whose rows sit on their limits is certified."""

GAP = {"normal_force": 1e-5, "friction_cone": 1e-5, "torsion": 1e-5, "fp_bounds": 1e-5, "joint_speed": 1e-6}
"""How far above the sampled maximum of a span its bound may stay (the branch and bound's
stopping gap), where the bound matters: a possible violation or a family's worst value."""

UNITS = {"normal_force": "N", "friction_cone": "N", "torsion": "N", "fp_bounds": "N",
         "joint_speed": "fraction of qdot_max"}

DEFAULT_PIECES = 256
"""Table rows for a plan whose options have none (``feature_pieces = 0``): the default's."""


def _row_vector(per_family: dict[str, float]) -> np.ndarray:
    out = np.zeros(N_ROWS)
    for f, rows in FAMILY_ROWS.items():
        out[list(rows)] = per_family[f]
    return out


@dataclasses.dataclass(frozen=True)
class Certificate:
    """Certified bounds of a plan's point rows over every instant of the motion.

    ``rows`` (N, 34): the bound of each point row on each interval (N for the ten no-slip
    rows of :data:`jaxgrasp.model.friction.NO_SLIP_NAMES`, fraction of qdot_max for the 24
    joint-speed rows q_dot/qdot_max - 1, -q_dot/qdot_max - 1), the OCP's point-row order.
    """

    bound: dict[str, float]
    """per family, the certified upper bound of its largest row value over the motion
    (<= 0: within the limit; joint speed: max |q_dot|/qdot_max - 1)."""
    sampled: dict[str, float]
    """per family, the largest row value the fine grid (or the enclosure's own instants) found."""
    interval: dict[str, int]
    """per family, the interval whose bound is the family's."""
    rows: np.ndarray
    spans: int
    """polynomial spans bounded (after the branch and bound)."""
    rounds: int
    """rounds of cuts of the branch and bound."""
    seconds: float
    """wall time of the certification (the table's evaluation included)."""
    table_gap: dict[str, float] | None = None
    """per family, the largest |table row - exact row| at the fine grid's instants: the part
    the certificate does not enclose (sampled)."""

    @property
    def certified(self) -> bool:
        return all(self.bound[f] <= TOLERANCE[f] for f in FAMILY_ROWS)

    def margin(self, family: str) -> float:
        """What is left to the family's limit (negative: the certified violation)."""
        return -self.bound[family]

    def worst(self) -> tuple[str, float]:
        """(family, bound) of the family furthest above its tolerance."""
        f = max(FAMILY_ROWS, key=lambda f: self.bound[f] - TOLERANCE[f])
        return f, self.bound[f]

    def excess(self) -> np.ndarray:
        """(N, 34) how far each interval's row bound is above zero (0 where within)."""
        return np.maximum(self.rows, 0.0)

    def to_json(self) -> dict[str, Any]:
        """The plan JSON's ``certificate``: per family the bound, the margin, the interval
        where it is tightest, the sampled worst value, the tolerance, the table gap."""
        fams = {}
        for f in FAMILY_ROWS:
            fams[f] = {"bound": self.bound[f], "margin": self.margin(f), "interval": self.interval[f],
                       "sampled": self.sampled[f], "tolerance": TOLERANCE[f], "unit": UNITS[f]}
            if self.table_gap is not None:
                fams[f]["table_gap"] = self.table_gap[f]
        return {"kind": "feasibility", "certified": self.certified, "families": fams,
                "spans": self.spans, "rounds": self.rounds, "seconds": self.seconds,
                "covers": "the tabulated reduced model at every instant; table_gap (sampled) is not enclosed"}


@functools.cache
def _table_program(pieces: int):
    from jaxgrasp.ocp import features
    from jaxgrasp.ocp.options import OCPOptions

    opts = OCPOptions(feature_pieces=pieces)
    return jax.jit(lambda scn: features.feature_table(scn, opts))


def feature_table(scn, feature_pieces: int = 0) -> tuple[np.ndarray, int]:
    """(table (R, 6, 44), pieces) of the reduced form's features of ``scn`` (numpy)."""
    table, pieces = _table_program(feature_pieces or DEFAULT_PIECES)(scn.unlabelled())
    return np.asarray(table), int(pieces)


def scenario_limits(scn) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """(qdot_max (6,), (mu*, c, fp_min, fp_max)) of the rows."""
    return np.asarray(scn.qdot_max, float), (float(scn.mu_star), float(scn.torsion_coeff),
                                             float(scn.fp_min), float(scn.fp_max))


def sampled_worst(samples: dict[str, np.ndarray]) -> dict[str, float]:
    """Per family, the largest row value of a fine grid's samples (``Verification.samples``)."""
    ns, ratio = np.asarray(samples["no_slip"]), np.asarray(samples["ratio"])
    out = {f: float(np.max(ns[:, list(rows)])) for f, rows in FAMILY_ROWS.items() if f != "joint_speed"}
    out["joint_speed"] = float(np.max(ratio)) - 1.0
    return out


def table_gap(table, pieces: int, scn, samples: dict[str, np.ndarray]) -> dict[str, float]:
    """Per family, max |row from the table - row from the exact kinematics| at the fine
    grid's instants (the samples of :func:`jaxgrasp.ocp.verify.verify_plan`)."""
    s = np.clip(np.asarray(samples["s"], float), 0.0, 1.0)
    i = np.clip(np.floor(s * pieces), 0, pieces - 1).astype(int)
    t = s * pieces - i
    c = np.asarray(table)[i]                                              # (n, 6, 44)
    F = c[:, 5]
    for k in range(4, -1, -1):
        F = F * t[:, None] + c[:, k]
    qdot_max, mu_c = scenario_limits(scn)
    one = lambda a: np.asarray(a, float)[:, None]
    mo = {"s_dot": one(samples["s_dot"]), "s_ddot": one(samples["s_ddot"]), "f_p": one(samples["f_p"])}
    P = enclosure.row_polys(F[..., None], mo, qdot_max)
    rows = enclosure.rows_at(P, np.zeros(1), mu_c)[:, 0]
    q_tab = rows[:, 10:22] + 1.0                                          # q_dot / qdot_max, signed
    q_ex = np.asarray(samples["q_dot"]) / np.concatenate([qdot_max, qdot_max])
    out = {f: float(np.max(np.abs(rows[:, list(r)] - np.asarray(samples["no_slip"])[:, list(r)])))
           for f, r in FAMILY_ROWS.items() if f != "joint_speed"}
    out["joint_speed"] = float(np.max(np.abs(q_tab - q_ex)))
    return out


def certify_plan(scn, t_e, x, u, *, feature_pieces: int = 0, samples: dict | None = None,
                 rounds: int = 10) -> Certificate:
    """The :class:`Certificate` of the plan (t_e, node states x (N+1, >=6), jerks u (N, 2),
    SI units) on ``scn``; ``samples``: the fine grid's (``Verification.samples``), for the
    sampled worst values and the table gap (else the enclosure's own instants)."""
    t0 = time.perf_counter()
    x, u = np.asarray(x, float), np.asarray(u, float)
    table, pieces = feature_table(scn, feature_pieces)
    qdot_max, mu_c = scenario_limits(scn)
    enc = enclosure.enclose(table, pieces, float(t_e), x, u, qdot_max, mu_c,
                            _row_vector(TOLERANCE), _row_vector(GAP), rounds)
    up = enc["upper"]
    bound, interval = {}, {}
    for f, rows in FAMILY_ROWS.items():
        per_interval = up[:, list(rows)].max(1)
        interval[f] = int(np.argmax(per_interval))
        bound[f] = float(per_interval[interval[f]])
    if samples is not None:
        sampled, gap = sampled_worst(samples), table_gap(table, pieces, scn, samples)
    else:
        sampled = {f: float(enc["sampled"][:, list(rows)].max()) for f, rows in FAMILY_ROWS.items()}
        gap = None
    return Certificate(bound=bound, sampled=sampled, interval=interval, rows=up, spans=enc["spans"],
                       rounds=enc["rounds"], seconds=time.perf_counter() - t0, table_gap=gap)


__all__ = ["GAP", "TOLERANCE", "Certificate", "certify_plan", "feature_table", "sampled_worst", "table_gap"]

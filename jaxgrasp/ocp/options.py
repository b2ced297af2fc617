"""The OCP's options and parameter sets: :class:`OCPOptions` (static: shapes, variant,
formulation), :class:`Scales` and :class:`Params` (traced), and the row counts."""

from __future__ import annotations
import dataclasses
from typing import Literal
import jax
from jaxtyping import Array, Float
from jaxgrasp.model import friction
from jaxgrasp.model import uncertainty as rset
from jaxgrasp.model.scenario import Scenario


Variant = Literal["const", "vary"]


Formulation = Literal["reduced", "full"]


N_NOSLIP = 10


N_JOINT = 24


T_MIN = 0.05
"""s, a lower bound on t_e that keeps h > 0 (never active on a sensible problem)."""


@dataclasses.dataclass(frozen=True)
class OCPOptions:
    """Static transcription options (they fix shapes; one compilation per value)."""

    variant: Variant = "const"
    """'const': one f_p for the whole motion; 'vary': f_p(t) optimised."""
    formulation: Formulation = "reduced"
    """'reduced': q(s) from IK; 'full': q as states integrated through J^-1 xi."""
    N: int = 100
    """Number of intervals."""
    constraint_points: int = 4
    """Constraint points (and RK4 steps of the full formulation) per interval; 1 = nodes only."""
    eps: float = 1e-3
    """N, smoothing of the friction-cone norm (conservative by eps/mu*)."""
    feature_pieces: int = 256
    """Reduced form: rows of the quintic Hermite table (:mod:`jaxgrasp.model.hermite`) of the s-only
    point features (q'(s) of the IK, the pad wrench coefficients) that the solver evaluates
    instead of the closed-form IK. The table has ``spans * (feature_pieces // spans)`` pieces
    (no piece straddles one of the path's B-spline spans), padded to ``feature_pieces`` rows,
    so paths of every control-point count share one solver program. Its error on the bundled
    paths is <= 4e-10 of each feature's range in value, <= 1e-7 in the first and <= 1.2e-5 in
    the second s-derivative (which only shape the Newton model; tests/test_hermite.py); plans
    are re-checked with the exact IK on the fine grid. 0: the exact features at every point
    and iteration."""
    robust: int = 0
    """Realisations R of an uncertainty set (:mod:`jaxgrasp.model.uncertainty`) whose contact rows are
    imposed at every point, sharing one motion and f_p (``Params.robust``); 0: the nominal
    problem. The point rows become 8 R contact rows, the f_p bounds and the joint speeds."""

    def __post_init__(self):
        if self.variant not in ("const", "vary"):
            raise ValueError(f"variant = {self.variant!r}: expected 'const' or 'vary'")
        if self.formulation not in ("reduced", "full"):
            raise ValueError(f"formulation = {self.formulation!r}: expected 'reduced' or 'full'")
        if not isinstance(self.N, int) or self.N < 2:
            raise ValueError(f"N = {self.N!r}: expected an integer >= 2")
        if not isinstance(self.constraint_points, int) or self.constraint_points < 1:
            raise ValueError(f"constraint_points = {self.constraint_points!r}: expected an integer >= 1")
        if not isinstance(self.feature_pieces, int) or self.feature_pieces < 0:
            raise ValueError(f"feature_pieces = {self.feature_pieces!r}: expected an integer >= 0")
        if not isinstance(self.robust, int) or self.robust < 0:
            raise ValueError(f"robust = {self.robust!r}: expected an integer >= 0 (realisations)")

    @property
    def n_x(self) -> int:
        return 6 if self.formulation == "reduced" else 18

    @property
    def n(self) -> int:
        return self.n_x + 2

    @property
    def n_contact(self) -> int:
        """No-slip rows per point: 8 per realisation (one for the nominal problem), then the f_p bounds."""
        return friction.N_SLIP * max(self.robust, 1) + 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scales:
    """Reference values of the scaled problem (traced: they depend on the scenario)."""

    T0: jax.Array
    """s, initial estimate of t_e (scale of time)."""
    F: jax.Array
    """N, force scale."""
    J0: jax.Array
    """objective scale."""
    w: Float[Array, "*b n"]
    """scale of each stage-vector entry."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """Everything numeric the stage functions need (the scenario and the scales)."""

    scn: Scenario
    scales: Scales
    features: Float[Array, "*b R 6 44"] | None = None
    """Hermite table of :func:`point_features` (reduced form, ``feature_pieces`` > 0), padded
    to R rows."""
    pieces: jax.Array | None = None
    """() number of pieces of ``features`` (its rows beyond are padding)."""
    robust: rset.RobustSet | None = None
    """The realisations whose contact rows are imposed (``OCPOptions.robust`` > 0), else None."""
    backoff: Float[Array, "*b N1 m_pt"] | None = None
    """(N+1, m_pt) amounts the point rows of each stage are tightened by (row + backoff <= 0, in
    the rows' scaled units), from a certificate's excess between the points
    (:mod:`jaxgrasp.planning.certified`); None: the rows as they are."""

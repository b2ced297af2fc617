"""What a rollout records at every control instant, and the result of one rollout."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np
from jaxtyping import Array, Float

from jaxgrasp.sim.plan import Plan
from jaxgrasp.sim.reference import Reference


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Records:
    """What a rollout records at every control instant (leading axis n)."""

    q: Float[Array, "*n 2 6"]
    """rad, measured joints."""
    box_pos: Float[Array, "*n 3"]
    """m, box centre C (body frame origin) in F_0."""
    box_quat: Float[Array, "*n 4"]
    """box orientation (w, x, y, z)."""
    pad_pos: Float[Array, "*n 2 3"]
    """m, pad centres (tcp sites) in F_0."""
    pad_mat: Float[Array, "*n 2 3 3"]
    """pad (tool) axes in F_0."""
    wrench: Float[Array, "*n 2 6"]
    """sensed pad-on-box wrenches [f; t] in F_0 (N, N m about the pad centre)."""
    qd_c: Float[Array, "*n 2 6"]
    """rad/s, commanded joint velocities."""
    dh_p: Float[Array, "*n 6"]
    """internal-wrench error Delta h_p (N, N m) seen by the controller."""


@dataclasses.dataclass
class RolloutResult:
    """Output of one rollout: reference, records, metrics (JSON-ready) and run info."""

    scn: Any
    """the scenario the plan was run on (its planned mu, mass and COM offset)."""
    plan: Plan
    """the plan that was executed."""
    mu_true: float
    """true friction coefficient of the pad-box contacts."""
    ref: Reference
    """the planned quantities at every control instant."""
    rec: Records
    """what the simulation recorded at every control instant."""
    metrics: dict
    """:class:`jaxgrasp.sim.metrics.Metrics` as plain Python (``Metrics.to_json``)."""
    wall_s: float
    """s, wall time of the simulation loop (compilation excluded)."""
    backend: str
    """``"c"`` (C MuJoCo) or ``"mjx"``."""
    qpos: np.ndarray | None = None
    """(n, nq) full qpos history (C back end), for videos."""


__all__ = ["Records", "RolloutResult"]

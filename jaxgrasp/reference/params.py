"""The numbers a built reference NLP is re-solved for, and the constant frames it reads.

Only the numbers of a :class:`~jaxgrasp.model.scenario.Scenario` and the constant matrices of
:mod:`jaxgrasp.model.frames` are read (as numpy arrays): no JAX model function enters the
reference, so it stays an independent check of the JAX model.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from jaxgrasp.model import frames as _frames

R_BL = np.asarray(_frames.R_BL, dtype=float)
"""(3, 3) F_l axes in F_b (read from jaxgrasp.model.frames as numbers)."""
R_L_TOOL = (np.asarray(_frames.R_L_TOOL_LEFT, dtype=float),
            np.asarray(_frames.R_L_TOOL_RIGHT, dtype=float))
"""Left and right tool (flange) axes in F_l."""


@dataclasses.dataclass(frozen=True)
class Params:
    """The NLP parameters p by name: CasADi scalars (symbols of p, or numbers)."""

    mass: Any
    """kg, box mass m."""
    size_a: Any
    """m, box edge a along the pad normal (the pads' distance)."""
    size_b: Any
    """m, box edge b."""
    size_c: Any
    """m, box edge c."""
    e_x: Any
    """m, centre-of-mass offset along x_l."""
    e_y: Any
    """m, centre-of-mass offset along y_l."""
    mu: Any
    """friction coefficient of the pads."""
    safety: Any
    """safety factor on mu (mu* = safety mu)."""
    pad_radius: Any
    """m, pad radius R (torsional friction 2/3 mu* R f_N)."""
    pad_offset: Any
    """m, flange-to-contact distance along the tool axis."""
    k1: Any
    """1/N, weight of f_p in the running cost 1 + k1 f_p + k2 u'u."""
    k2: Any
    """weight of the squared jerks in the running cost (SI)."""

    @classmethod
    def of(cls, p) -> "Params":
        """The named entries of a (12,) parameter vector (SX, MX or DM), in field order."""
        return cls(*(p[i] for i in range(len(PARAM_NAMES))))


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Params))
"""Entries of the NLP parameter vector p, in order."""


def scenario_params(scn) -> np.ndarray:
    """(12,) numeric NLP parameter vector p of :data:`PARAM_NAMES` from a Scenario."""
    size = np.asarray(scn.size, dtype=float)
    com = np.asarray(scn.com_offset, dtype=float)
    f = lambda x: float(np.asarray(x))  # noqa: E731
    return np.array([
        f(scn.mass), size[0], size[1], size[2], com[0], com[1], f(scn.mu), f(scn.safety),
        f(scn.pad_radius), f(scn.pad_offset), f(scn.k1), f(scn.k2),
    ])


def frozen_key(scn) -> tuple:
    """The scenario data frozen into a build (not NLP parameters): path, bases, IK seeds."""
    arr = lambda x: tuple(np.round(np.asarray(x, dtype=float).ravel(), 12))  # noqa: E731
    return (int(scn.degree), arr(scn.position), arr(scn.euler_xyz), arr(scn.left_base_xyz),
            arr(scn.left_base_rpy), arr(scn.right_base_xyz), arr(scn.right_base_rpy),
            arr(scn.q0_left), arr(scn.q0_right), bool(getattr(scn, "has_seeds", False)))

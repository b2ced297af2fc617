"""What a campaign run does (:class:`CampaignConfig`), the force-tracking indices of eqs.
36-38, and the verdict over its plans.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import numpy as np

VARIANTS = ("const", "vary")
CROSSCHECK_TOL = 1e-3
"""Relative difference of the objective or t_e from IPOPT's beyond which a plan is flagged."""

# The paper's published values (Tables 1-3 of Di Leva et al., section 5). Table 1 typesets the angular speed and acceleration as
# ||omega_dot||_max [rad/s] and ||omega_ddot||_max [rad/s^2]; by their units they are


# ---------------------------------------------------------------------------------------
# Eqs. 36-38
# ---------------------------------------------------------------------------------------


def force_accuracy(fN_exp: Sequence[float] | np.ndarray, fN_mod: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """(eps_max, eps_med) in % of eqs. 36-37 from the normal force of one pad, measured (or
    simulated) and modelled, at the same N_tot instants of the motion: eps_max compares the
    largest |f_N|, eps_med the mean |f_N| of eq. 38, each relative to the model's."""
    e, m = np.abs(np.asarray(fN_exp, dtype=float)), np.abs(np.asarray(fN_mod, dtype=float))
    if e.ndim != 1 or e.shape != m.shape or e.size == 0:
        raise ValueError(f"force_accuracy: need two equal 1-D sample arrays, got {e.shape} and {m.shape}")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(m))) or m.max() <= 0.0:
        raise ValueError("force_accuracy: non-finite samples or a model force that is zero throughout")
    eps_max = 100.0 * (e.max() - m.max()) / m.max()
    eps_med = 100.0 * (e.mean() - m.mean()) / m.mean()
    return float(eps_max), float(eps_med)


# ---------------------------------------------------------------------------------------
# Configuration and verdict
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CampaignConfig:
    """What one campaign run does (the command line's options)."""

    out: Path
    """output folder (created; must be new or empty)."""
    solver: str = "jax"
    """'jax' (cross-checked by IPOPT) or 'casadi' (IPOPT, the reference)."""
    scenarios: tuple[str, ...] = ("3D1", "3D2", "6D1", "6D2")
    """bundled names or TOML paths."""
    variants: tuple[str, ...] = VARIANTS
    """f_p variants planned for every scenario."""
    N: int = 100
    """intervals of the transcription."""
    constraint_points: int = 4
    """constraint points per interval (1 = nodes only, as the paper)."""
    crosscheck: bool = True
    """re-solve every JAX plan with IPOPT (ignored for solver 'casadi')."""
    rollout: bool = True
    """roll every plan out in the C MuJoCo cell."""
    t_squeeze: float = 3.0
    """s, squeeze-up before each rollout's motion (paper: about 3 s)."""
    t_after: float = 0.5
    """s, hold at the end pose after each rollout's motion."""
    workers: int | None = None
    """processes of the rollout and cross-check pool (None: one per usable core)."""

    def __post_init__(self):
        if self.solver not in ("jax", "casadi"):
            raise ValueError(f"solver: {self.solver!r} is not 'jax' or 'casadi'")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ValueError(f"variants: {bad or 'none'} (choose from {', '.join(VARIANTS)})")
        if not self.scenarios:
            raise ValueError("scenarios: none given")
        if self.N < 2:
            raise ValueError(f"N: {self.N} (need >= 2)")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers: {self.workers} (need >= 1)")
        if self.constraint_points < 1:
            raise ValueError(f"constraint_points: {self.constraint_points} (need >= 1)")

    @property
    def crosschecked(self) -> bool:
        return self.crosscheck and self.solver == "jax"


def verdict(rows: list[dict[str, Any]]) -> tuple[bool, list[str]]:
    """(all good, reasons) over the per-plan rows: converged, fine-grid check passed,
    IPOPT cross-check within CROSSCHECK_TOL (where run), box held (where rolled out): not
    dropped, and no slip start (tangential slip on a pad beyond the rollout's 1 mm threshold
    or a rotation beyond 1 deg; MuJoCo's soft-friction floor over a campaign motion is
    0.1-0.6 mm)."""
    reasons = []
    for r in rows:
        tag = f"{r['scenario']} {r['variant']}"
        if r["status"] != "converged":
            reasons.append(f"{tag}: plan {r['status']}")
        if not r["within"]:
            reasons.append(f"{tag}: fine-grid check failed ({r['worst'][0]} = {r['worst'][1]:.3g})")
        cc = r.get("crosscheck")
        if cc is not None:
            if cc.get("error"):
                reasons.append(f"{tag}: IPOPT cross-check failed to run ({cc['error']})")
            elif cc["status"] != "converged":
                reasons.append(f"{tag}: IPOPT cross-check {cc['status']}")
            elif cc["flag"]:
                reasons.append(f"{tag}: differs from IPOPT by {cc['rel_objective']:.2e} (objective), "
                               f"{cc['rel_t_e']:.2e} (t_e)")
        ro = r.get("rollout")
        if ro is not None:
            if ro.get("error"):
                reasons.append(f"{tag}: rollout failed to run ({ro['error']})")
            elif ro["metrics"]["dropped"]:
                reasons.append(f"{tag}: box dropped at t = {ro['metrics']['dropped_s']} s")
            elif ro["metrics"]["slip_started_s"] is not None:
                reasons.append(f"{tag}: box slipped from t = {ro['metrics']['slip_started_s']:.2f} s "
                               f"({ro['metrics']['slip_max_mm']:.1f} mm, {ro['metrics']['rot_slip_max_deg']:.2f} deg)")
    return not reasons, reasons

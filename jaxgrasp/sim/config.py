"""Host-side settings of a rollout: the phases, the controller period, the slip thresholds.

The phases (time t = 0 is the start of the motion; records start at -t_squeeze):

1. squeeze-up (``t_squeeze`` = 3 s before the motion, as in the paper): the box starts at
   the path start, held up by a supporting force m_true g at its COM (a hand); the desired
   internal force ramps smoothly from 0 to f_p(0) over the first half, then the support is
   released smoothly over the next quarter and the arms hold the box alone;
2. the motion, 0 <= t <= t_e: the desired pad poses, twists and f_p(t) follow the plan;
3. ``t_after`` of hold at the end pose.
"""

from __future__ import annotations

import dataclasses
import math

from jaxgrasp.sim.scene import SceneConfig


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """Host-side settings of a rollout (static)."""

    scene: SceneConfig = SceneConfig()
    """the simulated cell."""
    t_squeeze: float = 3.0
    """s, squeeze-up before the motion (paper: roughly 3 s)."""
    t_after: float = 0.5
    """s, hold at the end pose after the motion."""
    slip_threshold_mm: float = 1.0
    """tangential slip counted as the start of slipping (the cell's mu-independent floor
    over a ~5 s campaign motion is 0.1-0.4 mm, see ``slip_max_mm``)."""
    rot_threshold_deg: float = 1.0
    """rotation about the pad normal counted as the start of slipping."""
    drop_threshold_mm: float = 50.0
    """The box counts as dropped (lost from the grasp) once its centre is this far from the
    planned position after the support is released; nominal tracking is ~0.5 mm, and a
    dropped box's "slip" (tens of metres of fall) means nothing."""
    feedforward: bool = True
    """joint torque feed-forward M(q) q_ddot_d + bias - passive (the planned joint
    accelerations, the arms' own gravity and Coriolis terms, joint damping), as an
    industrial arm controller applies; without it the servos lag the plan by ~1 mm."""

    control_dt: float = 0.002
    """s, controller period (500 Hz, as in the paper); a multiple of the simulation step.
    Between controller updates the robots' own servos advance their joint reference with
    the last commanded joint velocity at every simulation step (like ``speedj``)."""

    @property
    def dt(self) -> float:
        """s, the controller period: the time step of the reference and of the records."""
        return self.control_dt

    @property
    def substeps(self) -> int:
        """simulation steps per controller period."""
        k = int(round(self.control_dt / self.scene.timestep))
        if k < 1 or abs(k * self.scene.timestep - self.control_dt) > 1e-12:
            raise ValueError(f"control_dt {self.control_dt} is not a multiple of the "
                             f"simulation step {self.scene.timestep}")
        return k

    @property
    def t_release(self) -> float:
        """s (negative), end of the support release; slip is measured from here."""
        return -0.25 * self.t_squeeze

    def n_steps(self, t_e: float) -> int:
        """Control periods of a rollout of a plan of motion time ``t_e``, all phases."""
        return int(math.ceil((self.t_squeeze + float(t_e) + self.t_after) / self.dt - 1e-9))


__all__ = ["RolloutConfig"]

"""The cell at the start of a rollout: the true box parameters, the placed C MuJoCo model.

Both back ends start from the same state: the arms at q(0) of the scenario's IK branches,
the box at the path start, at rest (MJX copies it from the C model).
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

from jaxgrasp.model import path
from jaxgrasp.sim import scene
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.reference import start_joints


def true_parameters(scn, mu_true=None, mass=None, com_offset=None) -> tuple[float, float, np.ndarray]:
    """(mu_true, mass kg, com_offset (2,) m) of the simulated box; None: the scenario's."""
    mu = float(scn.mu if mu_true is None else mu_true)
    m_true = float(scn.mass if mass is None else mass)
    com = np.asarray(scn.com_offset if com_offset is None else com_offset, dtype=float)
    return mu, m_true, com


def placed_cell(scn, cfg: RolloutConfig = RolloutConfig(), mu_true=None, mass=None,
                com_offset=None) -> tuple[mujoco.MjModel, scene.SceneIndex, mujoco.MjData]:
    """(model, index, data) of the cell with the given true box parameters (default the
    scenario's), arms at q(0) and box at the path start, at rest."""
    model = scene.build_model(scn, mu_true, mass=mass, com_offset=com_offset, cfg=cfg.scene)
    idx = scene.scene_index(model)
    data = mujoco.MjData(model)
    ql, qr = start_joints(scn)
    r0, R0 = path.object_pose(scn, jnp.asarray(0.0))
    scene.place(model, data, scn, ql, qr, np.asarray(r0), np.asarray(R0), idx)
    return model, idx, data


__all__ = ["true_parameters", "placed_cell"]

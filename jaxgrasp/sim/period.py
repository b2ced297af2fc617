"""One control period of the cell, shared by the C MuJoCo and the MJX back ends.

A period (500 Hz, ``RolloutConfig.control_dt``) reads the pad sensors and the joints, runs
the admittance controller once (:func:`jaxgrasp.sim.admittance.control_step`), then
advances the physics by ``RolloutConfig.substeps`` simulation steps. At every step the
robots' own servos advance their joint reference with the commanded joint velocity (like a
UR ``speedj``), the joint torque feed-forward M(q) q_ddot_d + bias - passive is applied
(the planned joint accelerations, the arms' gravity and Coriolis terms, the joint damping,
as an industrial arm controller applies them) and, during the squeeze-up, the supporting
force on the box. The poses and sensors after the first step's forward pass (those of
t_k) are recorded.

The back ends differ only in how they hold and step the physics (:class:`Physics`): the C
back end mutates an ``MjData`` in a Python loop, MJX returns new data inside a
``lax.scan``; the period itself is the same code.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

import jax.numpy as jnp
import numpy as np

from jaxgrasp.model.scenario import GRAVITY
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.records import Records


@runtime_checkable
class Physics(Protocol):
    """What a control period needs from a physics back end; ``d`` is its simulation state."""

    xp: Any
    """the array module of the back end's inputs (``numpy`` or ``jax.numpy``)."""

    def arm_joints(self, d) -> Any:
        """(2, 6) rad, measured joints of both arms."""

    def feedforward(self, d, qdd_arm) -> Any:
        """(12,) N m, M(q) q_ddot_d + bias - passive on the arm joints, for q_ddot_d (12,)."""

    def apply(self, d, ctrl, tau_arm, box_wrench) -> Any:
        """``d`` with the servo inputs ``ctrl`` (12,), the arm torques ``tau_arm`` (12,) or
        None (left as they are) and the box's external wrench (6,) set."""

    def step(self, d) -> Any:
        """``d`` advanced by one simulation step."""

    def observe(self, d) -> tuple:
        """(box position (3,), box quaternion (4,), pad centres (2, 3), pad axes (2, 3, 3),
        pad-on-box wrenches (2, 6)) after the last forward pass, copied out of ``d``."""


Controller = Callable[[Any, Any, Any], tuple]
"""f(controller state, measured joints (2, 6), d) -> (new state, servo reference q_ref (2, 6)
at the period start, commanded joint velocities (2, 6), internal-wrench error (6,))."""


def servo_ctrl(cfg: RolloutConfig, q_ref, qd, j=0, xp=jnp):
    """Position-servo input for simulation sub-step j of a control period: the reference
    at the start of that sub-step, q_ref + j h q_dot_c (the servo force is evaluated at the
    start of the step), plus (kv / kp) q_dot_c, so that the joint torque is
    kp (q_ref - q) + kv (q_dot_c - q_dot)."""
    ratio = xp.asarray(np.asarray(cfg.scene.kv) / np.asarray(cfg.scene.kp))
    u = q_ref + (ratio + j * cfg.scene.timestep) * qd
    return u.reshape(u.shape[:-2] + (12,))


def pad_wrenches(sens, site_mat, adr: np.ndarray, pad_mass: np.ndarray, xp=jnp):
    """Sensor data -> (2, 6) world wrenches [f; t] of the pads on the box.

    The force sensor at a pad centre reads the force of the flange on the pad skin,
    f_s = m_pad (a - g) + f_pad_on_box; the accelerometer there reads a - g; both in the
    site frame. So f_pad_on_box = R (f_s - m_pad acc_s); the torque about the site needs no
    correction (the skin's centre of mass is at the site; its angular inertia is ~1e-4 kg m^2).
    """
    rows = []
    for j in range(2):
        R = site_mat[j].reshape(3, 3)
        f = sens[adr[j, 0]:adr[j, 0] + 3] - float(pad_mass[j]) * sens[adr[j, 2]:adr[j, 2] + 3]
        tq = sens[adr[j, 1]:adr[j, 1] + 3]
        rows.append(xp.concatenate([R @ f, R @ tq]))
    return xp.stack(rows)


def support_wrench(m_true, support_k, xp=jnp):
    """(6,) the hand's upward force m_true g support_k on the box COM (squeeze-up only)."""
    return xp.asarray([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]) * (m_true * GRAVITY * support_k)


def control_period(phys: Physics, controller: Controller, cfg: RolloutConfig, st, d,
                   qdd_arm, box_wrench) -> tuple[Any, Any, Records]:
    """One control period from simulation state ``d`` and controller state ``st``:
    (new ``d``, new ``st``, the :class:`Records` row of this instant).

    ``qdd_arm`` (12,): planned joint accelerations of the feed-forward; ``box_wrench`` (6,):
    the external wrench on the box over the period (:func:`support_wrench`).
    """
    q = phys.arm_joints(d)
    # control from the sensors of the last forward pass (one simulation step old)
    st1, q_ref, qd, dh_p = controller(st, q, d)
    obs = None
    for j in range(cfg.substeps):
        tau = phys.feedforward(d, qdd_arm) if cfg.feedforward else None
        d = phys.step(phys.apply(d, servo_ctrl(cfg, q_ref, qd, j, xp=phys.xp), tau, box_wrench))
        if j == 0:
            # the first sub-step's forward pass ran at t_k: these are of t_k
            obs = phys.observe(d)
    box_pos, box_quat, pad_pos, pad_mat, wrench = obs
    row = Records(q=q, box_pos=box_pos, box_quat=box_quat, pad_pos=pad_pos, pad_mat=pad_mat,
                  wrench=wrench, qd_c=qd, dh_p=dh_p)
    return d, st1, row


__all__ = ["Physics", "Controller", "servo_ctrl", "pad_wrenches", "support_wrench", "control_period"]

"""C MuJoCo back end: a Python loop of control periods stepping an ``MjData`` in place.

For single rollouts, the campaign and the tests. Two controllers run the same law: the NumPy
period of :mod:`jaxgrasp.sim.admittance_np` (the default: a jitted JAX call from Python per
2 ms period costs many times the physics, ``benchmarks/rollout_speed.py``), in a loop that
is :func:`jaxgrasp.sim.period.control_period` specialised to an in-place ``MjData`` (the same
steps in the same order, no per-step dispatch); or the JAX law of
:mod:`jaxgrasp.sim.admittance`, one compiled step on flat arrays serving every period, through
:func:`~jaxgrasp.sim.period.control_period` itself (``controller="jax"``, for comparison).
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxgrasp.sim import admittance
from jaxgrasp.model.scenario import GRAVITY
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots
from jaxgrasp.sim.admittance_np import NumpyAdmittance
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.metrics import metrics_json
from jaxgrasp.sim.period import control_period, pad_wrenches, support_wrench
from jaxgrasp.sim.plan import as_plan
from jaxgrasp.sim.records import Records, RolloutResult
from jaxgrasp.sim.reference import reference
from jaxgrasp.sim.scene import SceneIndex
from jaxgrasp.sim.start import placed_cell, true_parameters

_ST_TEMPLATE = AdmittanceState.initial(jnp.zeros((2, 6)))
_UNRAVEL_ST = ravel_pytree(_ST_TEMPLATE)[1]
_REF_TEMPLATE = ControlReference(p_d=jnp.zeros((2, 3)), R_d=jnp.zeros((2, 3, 3)),
                                 v_d=jnp.zeros((2, 3)), w_d=jnp.zeros((2, 3)),
                                 f_pd=jnp.zeros(()), z_l=jnp.zeros(3), r_BE=jnp.zeros((2, 3)))
_UNRAVEL_REF = ravel_pytree(_REF_TEMPLATE)[1]


@partial(jax.jit, static_argnames=("adr", "pm", "cfg"))
def _c_step(gains, robots, flat_st, row, sens, site_mat, q, *, adr, pm, cfg):
    """One controller period for the C back end on flat arrays (compiled once)."""
    st = _UNRAVEL_ST(flat_st)
    wrench = pad_wrenches(sens, site_mat, np.asarray(adr), np.asarray(pm))
    st1, qd, dh_p = admittance.control_step(gains, robots, st, _UNRAVEL_REF(row), wrench,
                                            q.reshape(2, 6))
    return ravel_pytree(st1)[0], st.q_ref, qd, dh_p


class CPhysics:
    """:class:`jaxgrasp.sim.period.Physics` over an ``MjData`` stepped in place."""

    xp = np

    def __init__(self, model: mujoco.MjModel, idx: SceneIndex):
        self.model, self.idx = model, idx
        self.qa, self.act, self.da = idx.qpos_arm.ravel(), idx.actuator.ravel(), idx.dof_arm.ravel()
        self.acc, self.tau = np.zeros(model.nv), np.zeros(model.nv)

    def arm_joints(self, d):
        return d.qpos[self.qa].copy().reshape(2, 6)

    def feedforward(self, d, qdd_arm):
        self.acc[self.da] = qdd_arm
        mujoco.mj_mulM(self.model, d, self.tau, self.acc)
        return self.tau[self.da] + d.qfrc_bias[self.da] - d.qfrc_passive[self.da]

    def apply(self, d, ctrl, tau_arm, box_wrench):
        d.ctrl[self.act] = ctrl
        if tau_arm is not None:
            d.qfrc_applied[self.da] = tau_arm
        d.xfrc_applied[self.idx.box_body] = box_wrench
        return d

    def step(self, d):
        mujoco.mj_step(self.model, d)
        return d

    def observe(self, d):
        b, tcp = self.idx.box_body, self.idx.tcp_site
        R_s = d.site_xmat[tcp].reshape(2, 3, 3)
        return (d.xpos[b].copy(), d.xquat[b].copy(), d.site_xpos[tcp], R_s,
                pad_wrenches(d.sensordata, R_s, self.idx.sensor_adr, self.idx.pad_mass, xp=np))


def rollout(scn, plan, mu_true: float | None = None, *, mass: float | None = None,
            com_offset=None, gains: AdmittanceGains = AdmittanceGains(),
            cfg: RolloutConfig = RolloutConfig(), keep_qpos: bool = False,
            progress: Callable[[int, int], None] | None = None,
            controller: str = "numpy") -> RolloutResult:
    """Run ``plan`` in C MuJoCo (true friction ``mu_true``, default the scenario's mu; true
    ``mass`` and ``com_offset`` default the scenario's); returns a :class:`RolloutResult`.
    ``progress(k, n)`` is called every 250 control periods (and at the end). ``controller``:
    the admittance law in NumPy (default) or the jitted JAX one (the same law, as MJX runs it)."""
    if controller not in ("numpy", "jax"):
        raise ValueError(f"controller must be 'numpy' or 'jax', got {controller!r}")
    plan = as_plan(plan)
    mu, m_true, com = true_parameters(scn, mu_true, mass, com_offset)
    n = cfg.n_steps(float(plan.t_e))
    ref = jax.jit(reference, static_argnums=(2, 3))(scn, plan, n, cfg)
    model, idx, data = placed_cell(scn, cfg, mu, m_true, com)
    run = _loop_numpy if controller == "numpy" else _loop_jax
    rec, qpos_hist, wall = run(model, idx, data, scn, ref, n, m_true, gains, cfg, keep_qpos, progress)
    records = Records(**{k: jnp.asarray(v) for k, v in rec.items()})
    return RolloutResult(scn=scn, plan=plan, mu_true=mu, ref=ref, rec=records,
                         metrics=metrics_json(scn, ref, records, mu, cfg), wall_s=wall,
                         backend="c", qpos=qpos_hist)


def _empty_records(n: int) -> dict[str, np.ndarray]:
    return {f.name: np.zeros((n,) + s) for f, s in zip(dataclasses.fields(Records), (
        (2, 6), (3,), (4,), (2, 3), (2, 3, 3), (2, 6), (2, 6), (6,)))}


def _loop_jax(model, idx, data, scn, ref, n, m_true, gains, cfg, keep_qpos, progress):
    """The periods through :func:`control_period` with the jitted JAX controller step."""
    phys = CPhysics(model, idx)
    robots = Robots.from_scenario(scn)
    flat_st = ravel_pytree(AdmittanceState.initial(jnp.asarray(phys.arm_joints(data))))[0]
    rows = np.asarray(jax.vmap(lambda r: ravel_pytree(r)[0])(ref.ctrl))
    adr = tuple(tuple(int(a) for a in r) for r in idx.sensor_adr)
    pm = tuple(float(x) for x in idx.pad_mass)
    support = np.asarray(ref.support)
    qdd = np.asarray(ref.qdd_d).reshape(n, 12)
    tcp = idx.tcp_site
    rec = _empty_records(n)
    qpos_hist = np.zeros((n, model.nq)) if keep_qpos else None

    def controller(st, q, d):   # the period k of the loop below
        st1, q_ref, qd, dh_p = _c_step(gains, robots, st, rows[k], d.sensordata.copy(),
                                       d.site_xmat[tcp].copy(), q, adr=adr, pm=pm, cfg=cfg)
        return st1, np.asarray(q_ref), np.asarray(qd), np.asarray(dh_p)

    t0 = time.perf_counter()
    for k in range(n):
        data, flat_st, row = control_period(phys, controller, cfg, flat_st, data, qdd[k],
                                            support_wrench(m_true, support[k], xp=np))
        for name, a in rec.items():
            a[k] = getattr(row, name)
        if keep_qpos:
            qpos_hist[k] = data.qpos
        if progress is not None and (k % 250 == 0 or k == n - 1):
            progress(k + 1, n)
    return rec, qpos_hist, time.perf_counter() - t0


def _loop_numpy(model, idx, data, scn, ref, n, m_true, gains, cfg, keep_qpos, progress):
    """The periods of :func:`control_period` for an in-place ``MjData`` and the NumPy
    controller: per period the controller, then ``cfg.substeps`` times the feed-forward
    torque, the servo input and ``mj_step``; the poses and raw sensors after the first
    sub-step are stored, the recorded wrenches computed from them after the loop."""
    ctl = NumpyAdmittance(gains, Robots.from_scenario(scn), ref.ctrl, idx.sensor_adr, idx.pad_mass,
                          data.qpos[idx.qpos_arm.ravel()].reshape(2, 6))
    qa, act, da = idx.qpos_arm.ravel(), idx.actuator.ravel(), idx.dof_arm.ravel()
    b, tcp = idx.box_body, idx.tcp_site
    # per-period inputs, vectorised once (support_wrench and servo_ctrl of jaxgrasp.sim.period)
    box_wrench = (np.asarray([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])[None]
                  * (m_true * GRAVITY * np.asarray(ref.support, dtype=np.float64))[:, None])
    qdd = np.asarray(ref.qdd_d, dtype=np.float64).reshape(n, 12)
    ratio = np.asarray(cfg.scene.kv) / np.asarray(cfg.scene.kp)
    coef = [ratio + j * cfg.scene.timestep for j in range(cfg.substeps)]
    # MjData's arrays are views of its buffers: bound once
    qpos, sens, site_xmat, ctrl = data.qpos, data.sensordata, data.site_xmat, data.ctrl
    xfrc, qfrc_applied = data.xfrc_applied, data.qfrc_applied
    qfrc_bias, qfrc_passive = data.qfrc_bias, data.qfrc_passive
    xpos, xquat, site_xpos = data.xpos, data.xquat, data.site_xpos
    acc, tau = np.zeros(model.nv), np.zeros(model.nv)
    # the feed-forward acts on the arm joints only: the full-length sum times this mask
    arm_mask = np.zeros(model.nv)
    arm_mask[da] = 1.0
    # the servo inputs in place when the actuators are 0..11 in arm-joint order
    ctrl2 = ctrl.reshape(2, 6) if np.array_equal(act, np.arange(ctrl.shape[0])) else None
    du = np.zeros((2, 6))
    step, mulM = mujoco.mj_step, mujoco.mj_mulM
    feedforward = cfg.feedforward
    rec = _empty_records(n)
    r_q, r_box_pos, r_box_quat = rec["q"], rec["box_pos"], rec["box_quat"]
    r_pad_pos, r_pad_mat, r_qd, r_dh_p = rec["pad_pos"], rec["pad_mat"], rec["qd_c"], rec["dh_p"]
    sens_hist = np.zeros((n, sens.shape[0]))
    qpos_hist = np.zeros((n, model.nq)) if keep_qpos else None

    t0 = time.perf_counter()
    for k in range(n):
        q = qpos[qa].reshape(2, 6)
        # control from the sensors of the last forward pass (one simulation step old)
        q_ref, qd, dh_p = ctl.step(k, sens, site_xmat[tcp], q)
        r_q[k], r_qd[k], r_dh_p[k] = q, qd, dh_p
        xfrc[b] = box_wrench[k]
        acc[da] = qdd[k]
        for j in range(len(coef)):
            if feedforward:
                # M(q) q_ddot_d + bias - passive, from the last forward pass (as CPhysics)
                mulM(model, data, tau, acc)
                np.add(tau, qfrc_bias, out=tau)
                np.subtract(tau, qfrc_passive, out=tau)
                np.multiply(tau, arm_mask, out=qfrc_applied)
            np.multiply(coef[j], qd, out=du)
            if ctrl2 is not None:
                np.add(q_ref, du, out=ctrl2)
            else:
                ctrl[act] = (q_ref + du).reshape(12)
            step(model, data)
            if j == 0:
                # the first sub-step's forward pass ran at t_k: these are of t_k
                r_box_pos[k], r_box_quat[k], sens_hist[k] = xpos[b], xquat[b], sens
                r_pad_pos[k], r_pad_mat[k] = site_xpos[tcp], site_xmat[tcp].reshape(2, 3, 3)
        if keep_qpos:
            qpos_hist[k] = qpos
        if progress is not None and (k % 250 == 0 or k == n - 1):
            progress(k + 1, n)
    wall = time.perf_counter() - t0
    # the recorded pad-on-box wrenches, all periods at once (pad_wrenches of jaxgrasp.sim.period)
    W = r_pad_mat @ (sens_hist[:, ctl.sens_ft] - ctl.acc_mass * sens_hist[:, ctl.sens_acc])
    rec["wrench"] = np.swapaxes(W, -1, -2).reshape(n, 2, 6)
    return rec, qpos_hist, wall


__all__ = ["CPhysics", "rollout"]

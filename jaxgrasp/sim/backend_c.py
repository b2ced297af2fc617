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
from types import SimpleNamespace
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxgrasp.sim import admittance
from jaxgrasp.model.scenario import GRAVITY
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots
from jaxgrasp.sim.admittance_np import NumpyAdmittance, index_view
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
    sub-step are stored, the recorded wrenches computed from them after the loop. The
    ``MjData`` arrays are read and written through views made once (:func:`_views`): a
    gather or a scatter per period costs as much as the arithmetic it feeds."""
    v = _views(model, idx, data)
    ctl = NumpyAdmittance(gains, Robots.from_scenario(scn), ref.ctrl, idx.sensor_adr, idx.pad_mass,
                          v.q.copy())
    sens = data.sensordata
    ctl.bind_sensors(sens)
    # per-period inputs, vectorised once (support_wrench and servo_ctrl of jaxgrasp.sim.period)
    box_wrench = (np.asarray([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])[None]
                  * (m_true * GRAVITY * np.asarray(ref.support, dtype=np.float64))[:, None])
    qdd = np.asarray(ref.qdd_d, dtype=np.float64).reshape(n, 2, 6)
    ratio = np.asarray(cfg.scene.kv) / np.asarray(cfg.scene.kp)
    coef = np.stack([np.broadcast_to(ratio + j * cfg.scene.timestep, (2, 6)) for j in range(cfg.substeps)])
    u = np.zeros_like(coef)
    q_v, site_mat, ctrl_v, acc, acc_v, box_w = v.q, v.site_mat, v.ctrl, v.acc, v.acc_arm, v.box_wrench
    tau, tau_a, bias_a, passive_a, applied_a = v.tau, v.tau_arm, v.bias_arm, v.passive_arm, v.applied_arm
    box_pos, box_quat, pad_pos, pad_mat, qpos = v.box_pos, v.box_quat, v.pad_pos, v.site_mat, data.qpos
    step, mulM, add, subtract, multiply = mujoco.mj_step, mujoco.mj_mulM, np.add, np.subtract, np.multiply
    feedforward, substeps = cfg.feedforward, range(cfg.substeps)
    rec = _empty_records(n)
    r_q, r_box_pos, r_box_quat = rec["q"], rec["box_pos"], rec["box_quat"]
    r_pad_pos, r_pad_mat, r_qd, r_dh_p = rec["pad_pos"], rec["pad_mat"], rec["qd_c"], rec["dh_p"]
    sens_hist = np.zeros((n, sens.shape[0]))
    qpos_hist = np.zeros((n, model.nq)) if keep_qpos else None

    t0 = time.perf_counter()
    for k in range(n):
        r_q[k] = q_v
        # control from the sensors of the last forward pass (one simulation step old)
        q_ref, qd, dh_p = ctl.step(k, sens, site_mat, r_q[k])
        r_qd[k], r_dh_p[k] = qd, dh_p
        box_w[...] = box_wrench[k]
        acc_v[...] = qdd[k]
        add(q_ref, multiply(coef, qd, out=u), out=u)     # the servo input of every sub-step
        for j in substeps:
            if feedforward:
                # M(q) q_ddot_d + bias - passive on the arm dofs, from the last forward pass
                mulM(model, data, tau, acc)
                add(tau_a, bias_a, out=applied_a)
                subtract(applied_a, passive_a, out=applied_a)
            ctrl_v[...] = u[j]
            step(model, data)
            if j == 0:
                # the first sub-step's forward pass ran at t_k: these are of t_k
                r_box_pos[k], r_box_quat[k], sens_hist[k] = box_pos, box_quat, sens
                r_pad_pos[k], r_pad_mat[k] = pad_pos, pad_mat
        if keep_qpos:
            qpos_hist[k] = qpos
        if progress is not None and (k % 250 == 0 or k == n - 1):
            progress(k + 1, n)
    wall = time.perf_counter() - t0
    # the recorded pad-on-box wrenches, all periods at once (pad_wrenches of jaxgrasp.sim.period)
    W = r_pad_mat @ (sens_hist[:, ctl.sens_ft] - ctl.acc_mass * sens_hist[:, ctl.sens_acc])
    rec["wrench"] = np.swapaxes(W, -1, -2).reshape(n, 2, 6)
    return rec, qpos_hist, wall


def _views(model, idx: SceneIndex, data) -> SimpleNamespace:
    """Views, made once, of what the NumPy loop reads and writes in ``data`` every period
    (the cell's index layout makes each an arithmetic progression: :func:`index_view`), and
    of the feed-forward buffers ``acc`` and ``tau`` (nv,)."""
    acc, tau = np.zeros(model.nv), np.zeros(model.nv)
    want = {"q": (data.qpos, idx.qpos_arm), "ctrl": (data.ctrl, idx.actuator),
            "acc_arm": (acc, idx.dof_arm), "tau_arm": (tau, idx.dof_arm),
            "bias_arm": (data.qfrc_bias, idx.dof_arm), "passive_arm": (data.qfrc_passive, idx.dof_arm),
            "applied_arm": (data.qfrc_applied, idx.dof_arm), "pad_pos": (data.site_xpos, idx.tcp_site),
            "site_mat": (data.site_xmat, idx.tcp_site)}
    out = {}
    for name, (a, i) in want.items():
        out[name] = index_view(a, i)
        if out[name] is None:
            raise ValueError(f"the cell's {name} indices {np.asarray(i).tolist()} are not evenly "
                             "spaced: the C back end's loop reads and writes through views")
    out["site_mat"] = out["site_mat"].reshape(2, 3, 3)
    b = int(idx.box_body)
    return SimpleNamespace(**out, acc=acc, tau=tau, box_wrench=data.xfrc_applied[b],
                           box_pos=data.xpos[b], box_quat=data.xquat[b])


__all__ = ["CPhysics", "rollout"]

"""C MuJoCo back end: a Python loop of control periods over a jitted controller step.

For single rollouts and the tests; the controller runs on flat arrays so that one compiled
step serves every period (:func:`jaxgrasp.sim.period.control_period` is the period).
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
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots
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
            progress: Callable[[int, int], None] | None = None) -> RolloutResult:
    """Run ``plan`` in C MuJoCo (true friction ``mu_true``, default the scenario's mu; true
    ``mass`` and ``com_offset`` default the scenario's); returns a :class:`RolloutResult`.
    ``progress(k, n)`` is called every 250 control periods (and at the end)."""
    plan = as_plan(plan)
    mu, m_true, com = true_parameters(scn, mu_true, mass, com_offset)
    n = cfg.n_steps(float(plan.t_e))
    ref = jax.jit(reference, static_argnums=(2, 3))(scn, plan, n, cfg)
    model, idx, data = placed_cell(scn, cfg, mu, m_true, com)
    phys = CPhysics(model, idx)
    robots = Robots.from_scenario(scn)
    flat_st = ravel_pytree(AdmittanceState.initial(jnp.asarray(phys.arm_joints(data))))[0]
    rows = np.asarray(jax.vmap(lambda r: ravel_pytree(r)[0])(ref.ctrl))
    adr = tuple(tuple(int(a) for a in r) for r in idx.sensor_adr)
    pm = tuple(float(x) for x in idx.pad_mass)
    support = np.asarray(ref.support)
    qdd = np.asarray(ref.qdd_d).reshape(n, 12)
    tcp = idx.tcp_site
    rec = {f.name: np.zeros((n,) + s) for f, s in zip(dataclasses.fields(Records), (
        (2, 6), (3,), (4,), (2, 3), (2, 3, 3), (2, 6), (2, 6), (6,)))}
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
    wall = time.perf_counter() - t0
    records = Records(**{k: jnp.asarray(v) for k, v in rec.items()})
    return RolloutResult(scn=scn, plan=plan, mu_true=mu, ref=ref, rec=records,
                         metrics=metrics_json(scn, ref, records, mu, cfg), wall_s=wall,
                         backend="c", qpos=qpos_hist)


__all__ = ["CPhysics", "rollout"]

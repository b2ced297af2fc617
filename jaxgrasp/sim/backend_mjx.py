"""MJX back end: the whole rollout under ``jit`` in one ``lax.scan`` of control periods.

:func:`make_rollout_mjx` gives a pure function of the true mu, mass, COM offset and plan,
so a batch of worlds is one ``vmap`` (:func:`batch_metrics_fn`, :func:`rollout_mjx_batch`).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from jaxgrasp.runtime.extras import require
from jaxgrasp.sim import admittance, scene
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, Robots
from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.metrics import Metrics, metrics, metrics_json
from jaxgrasp.sim.period import control_period, pad_wrenches, support_wrench
from jaxgrasp.sim.plan import Plan, as_plan
from jaxgrasp.sim.records import Records, RolloutResult
from jaxgrasp.sim.reference import Reference, control_reference_at, reference
from jaxgrasp.sim.start import placed_cell, true_parameters


def _mjx():
    """``mujoco.mjx``, or the one-line error naming the extra."""
    return require("mujoco.mjx", "sim", "the MJX back end")


class MJXPhysics:
    """:class:`jaxgrasp.sim.period.Physics` over MJX data (functional updates)."""

    xp = jnp

    def __init__(self, mx, idx: scene.SceneIndex):
        from mujoco.mjx._src import support as mjx_support

        self.mx, self.mul_m = mx, mjx_support.mul_m
        self.qa, self.act = jnp.asarray(idx.qpos_arm.ravel()), jnp.asarray(idx.actuator.ravel())
        self.da, self.tcp = jnp.asarray(idx.dof_arm.ravel()), jnp.asarray(idx.tcp_site)
        self.bb, self.adr, self.pm = idx.box_body, idx.sensor_adr, idx.pad_mass

    def arm_joints(self, d):
        return d.qpos[self.qa].reshape(2, 6)

    def feedforward(self, d, qdd_arm):
        acc = jnp.zeros(self.mx.nv).at[self.da].set(qdd_arm)
        tau = self.mul_m(self.mx, d, acc) + d.qfrc_bias - d.qfrc_passive
        return tau[self.da]

    def apply(self, d, ctrl, tau_arm, box_wrench):
        d = d.replace(ctrl=d.ctrl.at[self.act].set(ctrl),
                      xfrc_applied=d.xfrc_applied.at[self.bb].set(box_wrench))
        if tau_arm is not None:
            d = d.replace(qfrc_applied=jnp.zeros(self.mx.nv).at[self.da].set(tau_arm))
        return d

    def step(self, d):
        return _mjx().step(self.mx, d)

    def wrenches(self, d):
        """(2, 6) pad-on-box wrenches from the sensors of the last forward pass."""
        return pad_wrenches(d.sensordata, d.site_xmat[self.tcp], self.adr, self.pm)

    def observe(self, d):
        return (d.xpos[self.bb], d.xquat[self.bb], d.site_xpos[self.tcp],
                d.site_xmat[self.tcp].reshape(2, 3, 3), self.wrenches(d))


def mjx_setup(scn, cfg: RolloutConfig = RolloutConfig()):
    """(mujoco model, index, mjx model, mjx data at the start pose) for scenario ``scn``."""
    mjx = _mjx()
    model, idx, data = placed_cell(scn, cfg)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    # float64 quirk (DEPENDENCIES.md): step's output dtypes differ from put_data's
    shapes = jax.eval_shape(mjx.step, mx, dx)
    dx = jax.tree.map(lambda a, s: jnp.asarray(a, dtype=s.dtype), dx, shapes)
    return model, idx, mx, dx


def make_rollout_mjx(scn, n_steps: int, cfg: RolloutConfig = RolloutConfig(),
                     gains: AdmittanceGains = AdmittanceGains()):
    """A pure function f(mu_true, mass, com_offset, plan) -> (Reference, Records) running
    ``n_steps`` control steps in MJX; jit it, or vmap it over any of its arguments.

    The model is the scenario's cell; the true mu, mass and COM offset replace the model's
    fields (:func:`jaxgrasp.sim.scene.box_param_fields`) inside the traced function.
    """
    mjx = _mjx()
    model, idx, mx0, dx0 = mjx_setup(scn, cfg)
    robots = Robots.from_scenario(scn)

    def run(mu_true, mass, com_offset, plan: Plan):
        fields = scene.box_param_fields(model, scn, mu_true, mass, com_offset, cfg.scene, xp=jnp)
        mx = mx0.replace(**fields)
        phys = MJXPhysics(mx, idx)
        dx = mjx.forward(mx, dx0)
        ref = reference(scn, plan, n_steps, cfg)
        st = AdmittanceState.initial(phys.arm_joints(dx0))

        def body(carry, k):
            d, st = carry

            def controller(st, q, d):
                st1, qd, dh_p = admittance.control_step(gains, robots, st, control_reference_at(ref, k),
                                                        phys.wrenches(d), q)
                return st1, st.q_ref, qd, dh_p

            d, st1, row = control_period(phys, controller, cfg, st, d, ref.qdd_d[k].reshape(12),
                                         support_wrench(mass, ref.support[k]))
            return (d, st1), row

        _, rec = jax.lax.scan(body, (dx, st), jnp.arange(n_steps))
        return ref, rec

    return run


def rollout_mjx(scn, plan, mu_true: float | None = None, *, mass: float | None = None,
                com_offset=None, gains: AdmittanceGains = AdmittanceGains(),
                cfg: RolloutConfig = RolloutConfig()) -> RolloutResult:
    """:func:`jaxgrasp.sim.backend_c.rollout` in MJX (one world, jitted); same result type."""
    plan = as_plan(plan)
    mu, m_true, com = true_parameters(scn, mu_true, mass, com_offset)
    n = cfg.n_steps(float(plan.t_e))
    run = jax.jit(make_rollout_mjx(scn, n, cfg, gains))
    t0 = time.perf_counter()
    ref, rec = jax.block_until_ready(run(jnp.asarray(mu), jnp.asarray(m_true),
                                         jnp.asarray(com, dtype=jnp.float64), plan))
    wall = time.perf_counter() - t0
    return RolloutResult(scn=scn, plan=plan, mu_true=mu, ref=ref, rec=rec,
                         metrics=metrics_json(scn, ref, rec, mu, cfg), wall_s=wall, backend="mjx")


def _vmapped(scn, n_steps: int, batched_plan: bool, gains: AdmittanceGains, cfg: RolloutConfig,
             traces: bool):
    """Jitted vmap over worlds of one MJX rollout: metrics, with (reference, records) if
    ``traces``."""
    run = make_rollout_mjx(scn, n_steps, cfg, gains)

    def one(mu, m, com, plan):
        ref, rec = run(mu, m, com, plan)
        met = metrics(scn, ref, rec, mu, cfg)
        return (met, ref, rec) if traces else met

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0 if batched_plan else None)))


def batch_metrics_fn(scn, n_steps: int, batched_plan: bool = False,
                     gains: AdmittanceGains = AdmittanceGains(),
                     cfg: RolloutConfig = RolloutConfig()):
    """Jitted f(mu_true (B,), mass (B,), com_offset (B, 2), plan) -> :class:`Metrics` of
    (B,) arrays, vmapped MJX rollouts that return only the metrics (no records leave the
    device: a batch of 1024 worlds of a 5 s plan holds ~2.5 GB of records inside the
    computation). ``batched_plan``: the plan's arrays carry the leading axis B. Compile
    once, call on chunks of a fixed size."""
    return _vmapped(scn, n_steps, batched_plan, gains, cfg, traces=False)


def rollout_mjx_batch(scn, plans, mu_true, mass, com_offset, *, n_steps: int | None = None,
                      gains: AdmittanceGains = AdmittanceGains(),
                      cfg: RolloutConfig = RolloutConfig()) -> tuple[Metrics, Reference, Records]:
    """Vmapped MJX rollouts over a batch: ``mu_true`` (B,), ``mass`` (B,), ``com_offset``
    (B, 2) and ``plans`` (a :class:`Plan` whose arrays carry the leading axis B, same N, or
    a single plan shared by all). Returns (:class:`Metrics` of (B,) arrays, reference,
    records). ``n_steps`` defaults to the longest plan's rollout."""
    if isinstance(plans, (list, tuple)):
        ps = [as_plan(p) for p in plans]
        plans = Plan(*(jnp.stack([getattr(p, f) for p in ps]) for f in ("t_e", "x", "u")))
    else:
        plans = as_plan(plans)
    mu_true = jnp.asarray(mu_true, dtype=jnp.float64)
    B = mu_true.shape[0]
    if n_steps is None:
        n_steps = cfg.n_steps(float(jnp.max(plans.t_e)))
    f = _vmapped(scn, n_steps, plans.x.ndim == 3, gains, cfg, traces=True)
    mass = jnp.broadcast_to(jnp.asarray(mass, dtype=jnp.float64), (B,))
    com_offset = jnp.broadcast_to(jnp.asarray(com_offset, dtype=jnp.float64), (B, 2))
    return f(mu_true, mass, com_offset, plans)


__all__ = ["MJXPhysics", "mjx_setup", "make_rollout_mjx", "rollout_mjx", "batch_metrics_fn",
           "rollout_mjx_batch"]

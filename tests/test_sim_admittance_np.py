"""The NumPy controller of the C back end (jaxgrasp.sim.admittance_np) against the JAX one
(jaxgrasp.sim.admittance.control_step): the same outputs to rounding on the sensor data and
joints recorded in a C MuJoCo rollout of a bundled plan, and the same rollout either way."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp import sim
from jaxgrasp.sim import admittance
from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, Robots
from jaxgrasp.sim.admittance_np import NumpyAdmittance, internal_tables
from jaxgrasp.sim.backend_c import CPhysics
from jaxgrasp.sim.period import control_period, pad_wrenches, support_wrench
from jaxgrasp.sim.reference import reference
from jaxgrasp.sim.start import placed_cell
from jaxgrasp.model import grasp

PLAN = Path(__file__).resolve().parent.parent / "experiments" / "results" / "plans" / "3D1_const_reduced_casadi.json"


def _scale_close(a, b, rtol=1e-10):
    """Equal to rounding: |a - b| <= rtol max|b| over the array (entries that are small
    differences of larger terms carry the rounding of those, not their own scale)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    assert np.max(np.abs(a - b)) <= rtol * scale, (np.max(np.abs(a - b)), scale)


def test_internal_tables_are_those_of_eq_8_and_9():
    r = np.random.default_rng(0).normal(size=(5, 2, 3))
    Vd, V = internal_tables(r)
    np.testing.assert_array_equal(Vd, np.asarray(grasp.internal_pinv(jnp.asarray(r[:, 0]), jnp.asarray(r[:, 1]))))
    np.testing.assert_array_equal(V, np.asarray(grasp.internal_basis(jnp.asarray(r[:, 0]), jnp.asarray(r[:, 1]))))


def _recorded_inputs(scn, cfg, gains):
    """Run the 3D1 const plan in C MuJoCo under the NumPy controller; the inputs and outputs
    of every period."""
    plan = sim.as_plan(PLAN)
    n = cfg.n_steps(float(plan.t_e))
    ref = jax.jit(reference, static_argnums=(2, 3))(scn, plan, n, cfg)
    model, idx, data = placed_cell(scn, cfg)
    phys = CPhysics(model, idx)
    ctl = NumpyAdmittance(gains, Robots.from_scenario(scn), ref.ctrl, idx.sensor_adr, idx.pad_mass,
                          phys.arm_joints(data))
    ins, outs = [], []
    k = 0

    def controller(st, q, d):
        sens, mat = d.sensordata.copy(), d.site_xmat[idx.tcp_site].copy()
        out = ctl.step(k, sens, mat, q)
        ins.append((sens, mat, q.copy()))
        outs.append(tuple(np.array(o) for o in out) + (ctl.dr.copy(), ctl.q_cd.copy()))
        return st, *out

    support, qdd = np.asarray(ref.support), np.asarray(ref.qdd_d).reshape(n, 12)
    for k in range(n):
        data, _, _ = control_period(phys, controller, cfg, None, data, qdd[k],
                                    support_wrench(float(scn.mass), support[k], xp=np))
    return ref, idx, ins, outs


@pytest.mark.slow
def test_numpy_controller_matches_jax_on_recorded_sensor_data(scn_3d1):
    """Fed the same recorded sensors and joints period after period (squeeze-up, release,
    the whole motion, the hold), both controllers give the same commands, internal-wrench
    errors and admittance states to rounding."""
    cfg = sim.RolloutConfig(t_squeeze=1.0, t_after=0.2)
    gains = AdmittanceGains()
    ref, idx, ins, outs = _recorded_inputs(scn_3d1, cfg, gains)
    robots = Robots.from_scenario(scn_3d1)
    adr, pm = np.asarray(idx.sensor_adr), np.asarray(idx.pad_mass)

    def jax_step(st, inp):
        k, sens, mat, q = inp
        wrench = pad_wrenches(sens, mat, adr, pm)
        r = jax.tree.map(lambda a: a[k], ref.ctrl)
        st1, qd, dh_p = admittance.control_step(gains, robots, st, r, wrench, q)
        return st1, (st.q_ref, qd, dh_p, st1.dr, st1.q_cd)

    xs = (jnp.arange(len(ins)),) + tuple(jnp.asarray(np.stack(a)) for a in zip(*ins))
    st0 = AdmittanceState.initial(jnp.asarray(ins[0][2]))
    got = jax.jit(lambda st, xs: jax.lax.scan(jax_step, st, xs)[1])(st0, xs)
    assert len(ins) == cfg.n_steps(float(sim.as_plan(PLAN).t_e)) > 2500
    for name, mine, theirs in zip(("q_ref", "qd", "dh_p", "dr", "q_cd"), zip(*outs), got):
        mine, theirs = np.stack(mine), np.asarray(theirs)
        assert np.all(np.isfinite(mine)), name
        _scale_close(mine, theirs)
    # the data were those of a grasp: forces sensed
    assert np.max(np.abs(np.stack([o[2] for o in outs]))) > 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1"])
def test_c_rollout_is_the_same_with_either_controller(name, scn_3d1):
    """The C back end's loop with the NumPy controller (its default) and the period of
    jaxgrasp.sim.period with the jitted JAX controller record the same rollout to rounding
    (a squeeze-up, the release and a hold)."""
    cfg = sim.RolloutConfig(t_squeeze=0.6, t_after=0.0)
    plan = sim.static_plan(24.0, 0.1)
    a = sim.rollout(scn_3d1, plan, cfg=cfg)
    b = sim.rollout(scn_3d1, plan, cfg=cfg, controller="jax")
    for f in dataclasses.fields(sim.Records):
        _scale_close(getattr(a.rec, f.name), getattr(b.rec, f.name), rtol=1e-9)
    assert a.metrics["dropped"] == b.metrics["dropped"] is False
    with pytest.raises(ValueError, match="controller"):
        sim.rollout(scn_3d1, plan, cfg=cfg, controller="torch")

"""Plans, metrics and the two back ends (jaxgrasp.sim): plan parsing, the slip metric on
synthetic records, the physics of holding a box by friction both ways (holds above
m g / (2 f_p), slips below), MJX against C MuJoCo through the shared control period.
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgrasp.model import frames
from jaxgrasp import sim
from jaxgrasp.model.scenario import GRAVITY

from conftest import plan_json


def test_as_plan_accepts_json_dict_and_objects(tmp_path):
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 0] = np.linspace(0, 1, N + 1)
    x[:, 1] = 20.0
    rec = plan_json(x, 2.0)
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(rec))
    obj = type("Sol", (), dict(t_e=2.0, x=np.concatenate([x, np.zeros((N + 1, 12))], 1),
                               u=np.zeros((N, 2))))()
    for src in (rec, str(p), p, obj):
        plan = sim.as_plan(src)
        assert float(plan.t_e) == 2.0 and plan.x.shape == (N + 1, 6)
        assert np.allclose(np.asarray(plan.x), x)
    with pytest.raises(ValueError, match="missing keys"):
        sim.as_plan({k: v for k, v in rec.items() if k != "u"})
    with pytest.raises(ValueError, match="x must be"):
        sim.as_plan(dict(rec, u=np.zeros((N + 1, 2)).tolist()))


@pytest.mark.slow
def test_slip_series_measures_a_known_relative_motion(scn_3d1):
    """Synthetic records: the box slides 3 mm along a pad and turns 2 deg about its
    normal; the pads move rigidly with a common motion that must not count."""
    n = 50
    t = np.linspace(0, 1, n)
    Rz = np.asarray(frames.rot_z(jnp.asarray(np.radians(2.0) * t)))
    R_pad = np.asarray(frames.rot_y(jnp.asarray(0.3))) @ np.asarray(frames.rot_x(jnp.asarray(0.2)))
    common = np.stack([0.1 * t, -0.2 * t, 0.05 * t], -1)
    pads = np.stack([np.zeros(3), np.array([0.0, 0.0, 0.2])])
    pad_pos = pads[None] @ R_pad.T + common[:, None]
    pad_mat = np.broadcast_to(R_pad, (n, 2, 3, 3)).copy()
    slide = 0.003 * t[:, None] * R_pad[:, 0]               # along the pad x axis
    box_R = R_pad @ Rz                                     # turns about the pad normal
    b = np.array([0.1, 0.05, 0.1])                         # box origin from the contact point
    box_c = pad_pos[:, 0] + slide + np.einsum("nij,j->ni", box_R, b)
    quat = np.zeros((n, 4))
    for k in range(n):
        mujoco.mju_mat2Quat(quat[k], box_R[k].ravel())
    rec = sim.Records(q=jnp.zeros((n, 2, 6)), box_pos=jnp.asarray(box_c), box_quat=jnp.asarray(quat),
                     pad_pos=jnp.asarray(pad_pos), pad_mat=jnp.asarray(pad_mat),
                     wrench=jnp.zeros((n, 2, 6)), qd_c=jnp.zeros((n, 2, 6)), dh_p=jnp.zeros((n, 6)))
    tang, rot = (np.asarray(a) for a in sim.slip_series(scn_3d1, rec, 0))
    # both pad centres lie on the turn axis (the common pad normal): 3 mm, 2 deg each
    assert np.abs(tang[-1] * 1e3 - 3.0).max() < 1e-6
    assert abs(np.degrees(rot[-1, 0]) - 2.0) < 1e-9
    assert abs(np.degrees(rot[-1, 1]) - 2.0) < 1e-9
    assert tang[0].max() < 1e-12


def _static(scn, mu, hold=2.0):
    fp0 = 24.69
    res = sim.rollout(scn, sim.static_plan(fp0, hold), mu)
    return res, fp0


@pytest.mark.slow
def test_static_squeeze_holds_the_box(scn_3d1):
    """Squeeze at f_p(0) = 24.69 N (3D1's plan), true mu = the scenario's 0.53 (>= the
    required m g / (2 f_p) = 0.40): slip < 0.5 mm over the hold (from the release of the
    support, 2.75 s), creep < 0.1 mm/s, and the sensed normal forces equal f_p."""
    res, fp0 = _static(scn_3d1, None)
    m = res.metrics
    assert m["slip_max_mm"] < 0.5, m
    assert m["rot_slip_max_deg"] < 0.1, m
    t = np.asarray(res.ref.t)
    tang, _ = sim.slip_series(scn_3d1, res.rec, int(round(2.25 / 0.002)))
    tang = np.asarray(tang)
    k = np.searchsorted(t, 0.0)
    creep = (tang[-1] - tang[k]).max() / (t[-1] - t[k])
    assert creep < 1e-4, creep
    assert abs(m["fN_hold_l"] - fp0) < 0.5 and abs(m["fN_hold_r"] - fp0) < 0.5, m
    assert m["slip_started_s"] is None
    assert not m["dropped"] and m["dropped_s"] is None, m


def test_static_squeeze_below_the_required_friction_slips(scn_3d1):
    """Same squeeze at mu_true = 0.25, well below m g / (2 f_p) = 0.40: the box slides
    (> 5 mm) and the slip is flagged before the motion would start."""
    mu_req = float(scn_3d1.mass) * GRAVITY / (2 * 24.69)
    assert 0.25 < 0.7 * mu_req
    res, _ = _static(scn_3d1, 0.25)
    m = res.metrics
    assert m["slip_max_mm"] > 5.0, m
    assert m["slip_started_s"] is not None and m["slip_started_s"] < 0.0
    # it falls out of the grasp: flagged as dropped, before the motion would start and
    # together with the slip (the pads give way with it, so either may come first by ms)
    assert m["dropped"] and m["dropped_s"] < 0.0, m
    assert abs(m["dropped_s"] - m["slip_started_s"]) < 0.25, m


@pytest.mark.slow
def test_mjx_matches_c_mujoco_on_a_short_rollout(scn_3d1):
    """0.8 s (squeeze-up start) in MJX and C MuJoCo: box pose within 1e-9 m, sensed
    forces within 1e-6 N (float64; measured: 3e-12 m and 4e-8 N)."""
    pytest.importorskip("mujoco.mjx")
    cfg = sim.RolloutConfig(t_squeeze=0.6, t_after=0.0)
    plan = sim.static_plan(24.69, 0.2)
    rc = sim.rollout(scn_3d1, plan, cfg=cfg)
    rm = sim.rollout_mjx(scn_3d1, plan, cfg=cfg)
    assert np.abs(np.asarray(rc.rec.box_pos) - np.asarray(rm.rec.box_pos)).max() < 1e-9
    assert np.abs(np.asarray(rc.rec.box_quat) - np.asarray(rm.rec.box_quat)).max() < 1e-9
    assert np.abs(np.asarray(rc.rec.wrench) - np.asarray(rm.rec.wrench)).max() < 1e-6
    assert np.abs(np.asarray(rc.rec.q) - np.asarray(rm.rec.q)).max() < 1e-9
    # the squeeze is real: forces of several newtons at the end
    assert float(np.asarray(rc.rec.wrench)[-1, 0, 0]) > 5.0

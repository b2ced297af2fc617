"""Simulated cell, admittance controller and rollouts (issue 6).

Cross-checks against independent references: the scene's flange sites against the DH
forward kinematics, the controller's internal wrench against the grasp model (eq. 5-9),
its joint command against finite differences of the forward kinematics, the admittance's
steady state against K^-1, MJX against C MuJoCo, and the physics of holding a box by
friction both ways (holds above m g / (2 f_p), slips below).
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgrasp import admittance, arms, frames, grasp, kinematics, path, sim_scene
from jaxgrasp import rollout as ro
from jaxgrasp.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots
from jaxgrasp.scenario import GRAVITY, bundled_path, load_scenario


@pytest.fixture(scope="module")
def scn():
    return load_scenario(bundled_path("3D1"))


@pytest.fixture(scope="module")
def scn6():
    return load_scenario(bundled_path("6D1"))


# ---------------------------------------------------------------------------------------
# Scene
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["3D1", "6D1"])
def test_flange_sites_equal_dh_forward_kinematics(name):
    scn = load_scenario(bundled_path(name))
    model = sim_scene.build_model(scn)
    idx = sim_scene.scene_index(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    q0 = np.stack(ro.start_joints(scn))
    bases = sim_scene.base_poses(scn)
    for trial in range(4):
        q = q0 if trial == 0 else q0 + rng.uniform(-1.0, 1.0, q0.shape)
        data.qpos[idx.qpos_arm.ravel()] = q.ravel()
        mujoco.mj_kinematics(model, data)
        for j, (R_b, p_b) in enumerate(bases):
            T = np.asarray(kinematics.forward_kinematics(jnp.asarray(q[j])))
            R_w, p_w = R_b @ T[:3, :3], R_b @ T[:3, 3] + p_b
            s = idx.flange_site[j]
            assert np.abs(data.site_xpos[s] - p_w).max() < 1e-9
            assert np.abs(data.site_xmat[s].reshape(3, 3) - R_w).max() < 1e-9


def test_box_faces_at_the_contact_centres(scn6):
    """At a rotated path pose, the box face centres are E_j = r + R R_BL r_BE_j (docs/model.md),
    the pad centres of the IK start pose coincide with them, and the COM is at r."""
    scn = scn6
    model = sim_scene.build_model(scn)
    idx = sim_scene.scene_index(model)
    data = mujoco.MjData(model)
    s = 0.4
    r, R = (np.asarray(a) for a in path.object_pose(scn, jnp.asarray(s)))
    ql, qr = arms.joint_path(scn, jnp.asarray(s))
    sim_scene.place(model, data, scn, np.asarray(ql), np.asarray(qr), r, R, idx)
    assert np.abs(data.xipos[idx.box_body] - r).max() < 1e-12
    R0l, rl, rr = (np.asarray(a) for a in grasp.contact_frame(scn, jnp.asarray(R)))
    half = 0.5 * float(scn.size[0])
    C, Rb = data.xpos[idx.box_body], data.xmat[idx.box_body].reshape(3, 3)
    faces = [C - half * Rb[:, 0], C + half * Rb[:, 0]]
    for j, E in enumerate((r + rl, r + rr)):
        assert np.abs(faces[j] - E).max() < 1e-12
        assert np.abs(data.site_xpos[idx.tcp_site[j]] - E).max() < 1e-9
    # uniform-density inertia about the COM (docs/model.md), principal axes = F_b
    a, b, c = (float(x) for x in scn.size)
    m = float(scn.mass)
    expect = m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    assert np.allclose(model.body_inertia[idx.box_body], expect, rtol=1e-12)
    assert np.allclose(model.body_mass[idx.box_body], m)


def test_box_param_fields_equal_compiled_model(scn):
    """Changing mu, mass and COM offset in place gives the fields MuJoCo compiles."""
    built = sim_scene.build_model(scn, 0.3, mass=3.1, com_offset=[0.01, -0.02])
    edited = sim_scene.build_model(scn)
    sim_scene.set_box_params(edited, scn, 0.3, 3.1, [0.01, -0.02])
    for k in ("pair_friction", "body_mass", "body_inertia", "body_ipos", "body_subtreemass",
              "body_invweight0"):
        assert np.abs(getattr(built, k) - getattr(edited, k)).max() < 1e-12, k
    jfields = sim_scene.box_param_fields(edited, scn, jnp.asarray(0.3), jnp.asarray(3.1),
                                         jnp.asarray([0.01, -0.02]), xp=jnp)
    for k, v in jfields.items():
        assert np.abs(np.asarray(v) - getattr(built, k)).max() < 1e-12, k


def test_pad_ring_gives_the_model_torsion_capacity(scn):
    """Sphere centres on a ring of radius (2/3) R: sliding friction there resists a torque
    (2/3) mu R f_N, the limit of eq. (15) for a uniformly pressed disc."""
    model = sim_scene.build_model(scn)
    idx = sim_scene.scene_index(model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for j in range(2):
        site = data.site_xpos[idx.tcp_site[j]]
        Rs = data.site_xmat[idx.tcp_site[j]].reshape(3, 3)
        rel = (data.geom_xpos[idx.pad_geoms[j]] - site) @ Rs
        rs = sim_scene.SceneConfig().sphere_radius
        assert np.allclose(np.hypot(rel[:, 0], rel[:, 1]), 2 / 3 * float(scn.pad_radius))
        assert np.allclose(rel[:, 2], -rs)      # sphere tops in the pad plane


# ---------------------------------------------------------------------------------------
# Controller
# ---------------------------------------------------------------------------------------


def _model_reference(scn, s, s_dot, s_ddot, f_p):
    mo = path.object_motion(scn, jnp.asarray(s), jnp.asarray(s_dot), jnp.asarray(s_ddot))
    R0l, rl, rr = grasp.contact_frame(scn, mo.R)
    cw = grasp.contact_wrenches(scn, mo, jnp.asarray(f_p))
    E = jnp.stack([mo.r + rl, mo.r + rr])
    Rd = jnp.stack([R0l @ frames.R_L_TOOL_LEFT, R0l @ frames.R_L_TOOL_RIGHT])
    w = jnp.broadcast_to(mo.omega, (2, 3))
    v = mo.r_dot + jnp.cross(w, E - mo.r)
    ref = ControlReference(p_d=E, R_d=Rd, v_d=v, w_d=w, f_pd=jnp.asarray(f_p), z_l=R0l[:, 2],
                           r_BE=jnp.stack([rl, rr]))
    h = jnp.stack([jnp.concatenate([cw.f_l, cw.t_l]), jnp.concatenate([cw.f_r, cw.t_r])])
    return ref, h


def test_internal_wrench_of_the_model_distribution_is_f_p(scn6):
    """With the model's pad wrenches (eq. 10) the measured internal wrench is exactly
    [f_p z_l; 0] (V^dagger W^dagger = 0, V^dagger V = I), so the error vanishes; a 3 N
    extra squeeze on both pads shows up as Delta f_p = -3 N along z_l, +-3 N per robot."""
    ref, h = _model_reference(scn6, 0.37, 0.8, -1.3, 21.0)
    dh_p, dh = admittance.internal_wrench_error(ref, h)
    assert np.abs(np.asarray(dh_p)).max() < 1e-12
    assert np.abs(np.asarray(dh)).max() < 1e-12
    z = ref.z_l
    h2 = h.at[0, :3].add(3.0 * z).at[1, :3].add(-3.0 * z)
    dh_p, dh = admittance.internal_wrench_error(ref, h2)
    assert np.allclose(np.asarray(dh_p[:3]), -3.0 * np.asarray(z), atol=1e-12)
    assert np.allclose(np.asarray(dh[0, :3]), -3.0 * np.asarray(z), atol=1e-12)
    assert np.allclose(np.asarray(dh[1, :3]), 3.0 * np.asarray(z), atol=1e-12)


def test_admittance_steady_state_is_compliance():
    """A constant wrench error drives the offsets to K_t^-1 Delta f and K'_r eps = Delta t
    (eqs. 31-32), integrated for 400 s (the slowest mode, D_z / K_z, is 36 s)."""
    g = AdmittanceGains()
    st = AdmittanceState.initial(jnp.zeros((2, 6)))
    df = jnp.array([[2.0, -1.0, 3.0], [0.5, 0.0, -1.0]])
    dt_ = jnp.array([[0.4, 0.0, -0.2], [0.0, 0.1, 0.0]])

    def body(s, _):
        return admittance.admittance_update(g, s, df, dt_), None

    st, _ = jax.jit(lambda s: jax.lax.scan(body, s, None, length=200_000))(st)
    assert np.allclose(np.asarray(st.dr), np.asarray(df / g.K_t), rtol=1e-4)
    eta, eps = st.q_cd[..., :1], st.q_cd[..., 1:]
    Ke = g.K_r * eps
    k_eps = 2.0 * (eta * Ke + jnp.cross(eps, Ke))
    assert np.allclose(np.asarray(k_eps), np.asarray(dt_), atol=1e-9)
    assert np.allclose(np.linalg.norm(np.asarray(st.q_cd), axis=-1), 1.0, atol=1e-12)
    # the steady state is a fixed point of one step
    st1 = admittance.admittance_update(g, dataclasses.replace(st, dr=df / g.K_t,
                                                              dr_dot=0 * df), df, dt_)
    assert np.abs(np.asarray(st1.dr - df / g.K_t)).max() < 1e-15


def test_joint_command_reproduces_the_commanded_twist(scn6):
    """J(q) q_dot_c = flange twist: finite differences of the forward kinematics along
    q_dot_c give the commanded pad-centre velocity and angular velocity."""
    robots = Robots.from_scenario(scn6)
    q = jnp.stack([jnp.asarray(a) for a in arms.joint_path(scn6, jnp.asarray(0.3))])
    R_f, p_f = admittance.flange_pose(robots, q)
    p_tcp = p_f + robots.pad_offset * R_f[..., :, 2]
    v = jnp.array([[0.1, -0.2, 0.05], [0.0, 0.3, -0.1]])
    w = jnp.array([[0.2, 0.1, -0.3], [-0.1, 0.0, 0.4]])
    qd = admittance.joint_velocity_command(robots, q, p_tcp, R_f, v, w, pose_gain=0.0)
    h = 1e-6
    R1, p1 = admittance.flange_pose(robots, q + h * qd)
    R0, p0 = admittance.flange_pose(robots, q - h * qd)
    tcp1 = p1 + robots.pad_offset * R1[..., :, 2]
    tcp0 = p0 + robots.pad_offset * R0[..., :, 2]
    assert np.abs(np.asarray((tcp1 - tcp0) / (2 * h) - v)).max() < 1e-7
    W = (R1 - R0) / (2 * h) @ jnp.swapaxes(R_f, -1, -2)
    w_fd = jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)
    assert np.abs(np.asarray(w_fd - w)).max() < 1e-7


def test_control_step_jit_vmap(scn):
    ref, h = _model_reference(scn, 0.2, 0.5, 0.0, 20.0)
    q = jnp.stack([jnp.asarray(a) for a in arms.joint_path(scn, jnp.asarray(0.2))])
    robots, g = Robots.from_scenario(scn), AdmittanceGains()
    st = AdmittanceState.initial(q)
    f = jax.jit(lambda s, r, w, qq: admittance.control_step(g, robots, s, r, w, qq))
    one = f(st, ref, h, q)
    B = 3
    bat = lambda x: jnp.broadcast_to(x, (B,) + x.shape)  # noqa: E731
    many = jax.jit(jax.vmap(lambda s, r, w, qq: admittance.control_step(g, robots, s, r, w, qq)))(
        jax.tree.map(bat, st), jax.tree.map(bat, ref), bat(h), bat(q))
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(many)):
        assert np.allclose(np.asarray(b), np.asarray(a)[None], atol=1e-12)
    # the model wrenches at the planned pose: only the feed-forward twist is commanded
    xl, xr = arms.flange_twists(scn, jnp.asarray(0.2), jnp.asarray(0.5))
    qd_model = arms.joint_velocities(scn, q[0], q[1], jnp.asarray(0.2), jnp.asarray(0.5))
    assert np.abs(np.asarray(one[1]).ravel() - np.asarray(qd_model)).max() < 1e-3
    del xl, xr


# ---------------------------------------------------------------------------------------
# Plans and metrics
# ---------------------------------------------------------------------------------------


def _plan_json(x, t_e):
    """The node keys of ``python -m jaxgrasp.solve --json`` for states x (N+1, 6), zero jerks."""
    N = x.shape[0] - 1
    keys = ("s", "f_p", "s_dot", "fp_dot", "s_ddot", "fp_ddot")
    rec = {k: x[:, i].tolist() for i, k in enumerate(keys)}
    return {"scenario": "3D1", "status": "converged", "t": np.linspace(0, t_e, N + 1).tolist(),
            **rec, "u": np.zeros((N, 2)).tolist()}


def test_as_plan_accepts_json_dict_and_objects(tmp_path):
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 0] = np.linspace(0, 1, N + 1)
    x[:, 1] = 20.0
    rec = _plan_json(x, 2.0)
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(rec))
    obj = type("Sol", (), dict(t_e=2.0, x=np.concatenate([x, np.zeros((N + 1, 12))], 1),
                               u=np.zeros((N, 2))))()
    for src in (rec, str(p), p, obj):
        plan = ro.as_plan(src)
        assert float(plan.t_e) == 2.0 and plan.x.shape == (N + 1, 6)
        assert np.allclose(np.asarray(plan.x), x)
    with pytest.raises(ValueError, match="missing keys"):
        ro.as_plan({k: v for k, v in rec.items() if k != "u"})
    with pytest.raises(ValueError, match="x must be"):
        ro.as_plan(dict(rec, u=np.zeros((N + 1, 2)).tolist()))


def test_slip_series_measures_a_known_relative_motion(scn):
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
    rec = ro.Records(q=jnp.zeros((n, 2, 6)), box_pos=jnp.asarray(box_c), box_quat=jnp.asarray(quat),
                     pad_pos=jnp.asarray(pad_pos), pad_mat=jnp.asarray(pad_mat),
                     wrench=jnp.zeros((n, 2, 6)), qd_c=jnp.zeros((n, 2, 6)), dh_p=jnp.zeros((n, 6)))
    tang, rot = (np.asarray(a) for a in ro.slip_series(scn, rec, 0))
    # both pad centres lie on the turn axis (the common pad normal): 3 mm, 2 deg each
    assert np.abs(tang[-1] * 1e3 - 3.0).max() < 1e-6
    assert abs(np.degrees(rot[-1, 0]) - 2.0) < 1e-9
    assert abs(np.degrees(rot[-1, 1]) - 2.0) < 1e-9
    assert tang[0].max() < 1e-12


# ---------------------------------------------------------------------------------------
# Physics: static hold both ways, MJX against C MuJoCo
# ---------------------------------------------------------------------------------------


def _static(scn, mu, hold=2.0):
    fp0 = 24.69
    res = ro.rollout(scn, ro.static_plan(fp0, hold), mu)
    return res, fp0


def test_static_squeeze_holds_the_box(scn):
    """Squeeze at f_p(0) = 24.69 N (3D1's plan), true mu = the scenario's 0.53 (>= the
    required m g / (2 f_p) = 0.40): slip < 0.5 mm over the hold (from the release of the
    support, 2.75 s), creep < 0.1 mm/s, and the sensed normal forces equal f_p."""
    res, fp0 = _static(scn, None)
    m = res.metrics
    assert m["slip_max_mm"] < 0.5, m
    assert m["rot_slip_max_deg"] < 0.1, m
    t = np.asarray(res.ref.t)
    tang, _ = ro.slip_series(scn, res.rec, int(round(2.25 / 0.002)))
    tang = np.asarray(tang)
    k = np.searchsorted(t, 0.0)
    creep = (tang[-1] - tang[k]).max() / (t[-1] - t[k])
    assert creep < 1e-4, creep
    assert abs(m["fN_hold_l"] - fp0) < 0.5 and abs(m["fN_hold_r"] - fp0) < 0.5, m
    assert m["slip_started_s"] is None
    assert not m["dropped"] and m["dropped_s"] is None, m


def test_static_squeeze_below_the_required_friction_slips(scn):
    """Same squeeze at mu_true = 0.25, well below m g / (2 f_p) = 0.40: the box slides
    (> 5 mm) and the slip is flagged before the motion would start."""
    mu_req = float(scn.mass) * GRAVITY / (2 * 24.69)
    assert 0.25 < 0.7 * mu_req
    res, _ = _static(scn, 0.25)
    m = res.metrics
    assert m["slip_max_mm"] > 5.0, m
    assert m["slip_started_s"] is not None and m["slip_started_s"] < 0.0
    # it falls out of the grasp: flagged as dropped, before the motion would start and
    # together with the slip (the pads give way with it, so either may come first by ms)
    assert m["dropped"] and m["dropped_s"] < 0.0, m
    assert abs(m["dropped_s"] - m["slip_started_s"]) < 0.25, m


def test_mjx_matches_c_mujoco_on_a_short_rollout(scn):
    """0.8 s (squeeze-up start) in MJX and C MuJoCo: box pose within 1e-9 m, sensed
    forces within 1e-6 N (float64; measured: 3e-12 m and 4e-8 N)."""
    pytest.importorskip("mujoco.mjx")
    cfg = ro.RolloutConfig(t_squeeze=0.6, t_after=0.0)
    plan = ro.static_plan(24.69, 0.2)
    rc = ro.rollout(scn, plan, cfg=cfg)
    rm = ro.rollout_mjx(scn, plan, cfg=cfg)
    assert np.abs(np.asarray(rc.rec.box_pos) - np.asarray(rm.rec.box_pos)).max() < 1e-9
    assert np.abs(np.asarray(rc.rec.box_quat) - np.asarray(rm.rec.box_quat)).max() < 1e-9
    assert np.abs(np.asarray(rc.rec.wrench) - np.asarray(rm.rec.wrench)).max() < 1e-6
    assert np.abs(np.asarray(rc.rec.q) - np.asarray(rm.rec.q)).max() < 1e-9
    # the squeeze is real: forces of several newtons at the end
    assert float(np.asarray(rc.rec.wrench)[-1, 0, 0]) > 5.0


def test_cli_writes_the_json_keys(scn, tmp_path):
    """python -m jaxgrasp.rollout SCENARIO --plan PLAN.json --json OUT.json (short static
    plan: the 3-s squeeze-up, 0.3 s of hold)."""
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 1] = 24.69
    rec = _plan_json(x, 0.3)
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(rec))
    out = tmp_path / "out.json"
    assert ro.main([str(bundled_path("3D1")), "--plan", str(plan), "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    for k in ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_l_med",
              "eps_r_max", "eps_r_med", "slip_started_s"):
        assert k in got
    assert got["slip_started_s"] is None and got["slip_max_mm"] < 0.5
    assert ro.main([str(bundled_path("3D1")), "--plan", str(tmp_path / "missing.json")]) == 2


# ---------------------------------------------------------------------------------------
# Plan checks of the command line (issue 21): each refused before any simulation
# ---------------------------------------------------------------------------------------


def _static_plan_file(tmp_path, **changes):
    N = 4
    x = np.zeros((N + 1, 6))
    x[:, 1] = 24.69
    rec = {**_plan_json(x, 0.3), **changes}
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(rec))
    return p, rec


def _main_err(capsys, argv):
    rc = ro.main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


def test_cli_refuses_a_plan_that_is_not_converged(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path, status="infeasible")
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(p) in err and "'infeasible'" in err and "--force" in err


def test_cli_refuses_a_plan_of_another_scenario(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path)          # recorded for 3D1
    rc, err = _main_err(capsys, [str(bundled_path("6D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert "'3D1'" in err and "'6D1'" in err


def test_cli_refuses_a_certified_infeasible_record(tmp_path, capsys):
    """The status-and-reason JSON that solve writes for a certified-infeasible problem."""
    p = tmp_path / "inf.json"
    p.write_text(json.dumps({"scenario": "3D1", "status": "infeasible", "message": "..."}))
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and "'infeasible'" in err
    # --force cannot make a plan out of it: no trajectories, one-line error
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p), "--force"])
    assert rc == 2 and "missing keys" in err and str(p) in err


def test_cli_truncated_plan_names_the_file(tmp_path, capsys):
    p, rec = _static_plan_file(tmp_path)
    text = json.dumps(rec, indent=1)
    p.write_text(text[: len(text) // 2])
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(p) in err and "not valid JSON" in err
    for bad in ("[1, 2]", '"plan"', ""):
        p.write_text(bad)
        rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
        assert rc == 2 and str(p) in err and len(err.splitlines()) == 1


def test_cli_malformed_series_name_the_file_and_key(tmp_path, capsys):
    for changes, word in ((dict(u="zero"), "u"), (dict(s=[0.0, "0.5"]), "s"),
                          (dict(f_p=[1.0]), "differ in length"), (dict(t=[]), "t is empty")):
        p, _ = _static_plan_file(tmp_path, **changes)
        rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p)])
        assert rc == 2 and str(p) in err and word in err and len(err.splitlines()) == 1


def test_cli_force_runs_another_scenarios_plan_with_a_warning(tmp_path, capsys):
    p, _ = _static_plan_file(tmp_path, scenario="3D2")
    rc, err = _main_err(capsys, [str(bundled_path("3D1")), "--plan", str(p), "--force"])
    assert rc == 0
    assert "warning" in err and "'3D2'" in err

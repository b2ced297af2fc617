"""The simulated cell (jaxgrasp.sim.scene) against independent references: the flange
sites against the DH forward kinematics, the box faces against the contact centres, the
in-place parameter edits against a freshly compiled model, the pad ring's torsion capacity.
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgrasp.model import arms, grasp, kinematics, path
from jaxgrasp.sim import scene
from jaxgrasp.sim.reference import start_joints

from conftest import resolved


@pytest.mark.slow
@pytest.mark.parametrize("name", ["3D1", "6D1"])
def test_flange_sites_equal_dh_forward_kinematics(name):
    scn = resolved(name)
    model = scene.build_model(scn)
    idx = scene.scene_index(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    q0 = np.stack(start_joints(scn))
    bases = scene.base_poses(scn)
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


def test_box_faces_at_the_contact_centres(scn_6d1):
    """At a rotated path pose, the box face centres are E_j = r + R R_BL r_BE_j (docs/model.md),
    the pad centres of the IK start pose coincide with them, and the COM is at r."""
    scn = scn_6d1
    model = scene.build_model(scn)
    idx = scene.scene_index(model)
    data = mujoco.MjData(model)
    s = 0.4
    r, R = (np.asarray(a) for a in path.object_pose(scn, jnp.asarray(s)))
    ql, qr = arms.joint_path(scn, jnp.asarray(s))
    scene.place(model, data, scn, np.asarray(ql), np.asarray(qr), r, R, idx)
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


def test_box_param_fields_equal_compiled_model(scn_3d1):
    """Changing mu, mass and COM offset in place gives the fields MuJoCo compiles."""
    built = scene.build_model(scn_3d1, 0.3, mass=3.1, com_offset=[0.01, -0.02])
    edited = scene.build_model(scn_3d1)
    scene.set_box_params(edited, scn_3d1, 0.3, 3.1, [0.01, -0.02])
    for k in ("pair_friction", "body_mass", "body_inertia", "body_ipos", "body_subtreemass",
              "body_invweight0"):
        assert np.abs(getattr(built, k) - getattr(edited, k)).max() < 1e-12, k
    jfields = scene.box_param_fields(edited, scn_3d1, jnp.asarray(0.3), jnp.asarray(3.1),
                                         jnp.asarray([0.01, -0.02]), xp=jnp)
    for k, v in jfields.items():
        assert np.abs(np.asarray(v) - getattr(built, k)).max() < 1e-12, k


def test_pad_ring_gives_the_model_torsion_capacity(scn_3d1):
    """Sphere centres on a ring of radius (2/3) R: sliding friction there resists a torque
    (2/3) mu R f_N, the limit of eq. (15) for a uniformly pressed disc."""
    model = scene.build_model(scn_3d1)
    idx = scene.scene_index(model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for j in range(2):
        site = data.site_xpos[idx.tcp_site[j]]
        Rs = data.site_xmat[idx.tcp_site[j]].reshape(3, 3)
        rel = (data.geom_xpos[idx.pad_geoms[j]] - site) @ Rs
        rs = scene.SceneConfig().sphere_radius
        assert np.allclose(np.hypot(rel[:, 0], rel[:, 1]), 2 / 3 * float(scn_3d1.pad_radius))
        assert np.allclose(rel[:, 2], -rs)      # sphere tops in the pad plane

"""The generated UR10e description: committed files up to date, FK of the URDF and MJCF
(MuJoCo, pytorch-kinematics) equal to the DH model, inertias as published, two prefixed
arms in one scene, and a cross-check against MuJoCo Menagerie's independent UR10e."""

from __future__ import annotations

from pathlib import Path

import mujoco
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import kinematics as K
from jaxgrasp.model.description import generate as G

SHARED = Path(__file__).resolve().parents[2] / "shared"
MENAGERIE = SHARED / "menagerie" / "universal_robots_ur10e" / "ur10e.xml"

N_Q = 200
Q = np.random.default_rng(0).uniform(-np.pi, np.pi, (N_Q, 6))
T_DH = K.forward_kinematics(Q, xp=np)


def _mj_site_poses(model: mujoco.MjModel, site: str, qs: np.ndarray,
                   qadr: slice = slice(0, 6)) -> np.ndarray:
    data = mujoco.MjData(model)
    sid = model.site(site).id
    out = np.zeros((len(qs), 4, 4))
    for k, q in enumerate(qs):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        out[k, :3, :3] = data.site_xmat[sid].reshape(3, 3)
        out[k, :3, 3] = data.site_xpos[sid]
        out[k, 3, 3] = 1.0
    return out


def _errors(T: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Max position error (m) and max rotation-matrix entry error."""
    return (float(np.linalg.norm(T[:, :3, 3] - ref[:, :3, 3], axis=-1).max()),
            float(np.abs(T[:, :3, :3] - ref[:, :3, :3]).max()))


def test_committed_files_are_generated():
    assert G.URDF_PATH.read_text() == G.ur10e_urdf()
    assert G.MJCF_PATH.read_text() == G.ur10e_mjcf()


def test_write_files_round_trip(tmp_path):
    urdf, mjcf = G.write_files(tmp_path)
    assert urdf.read_text() == G.URDF_PATH.read_text()
    assert mjcf.read_text() == G.MJCF_PATH.read_text()


def test_mjcf_flange_matches_dh():
    model = mujoco.MjModel.from_xml_path(str(G.MJCF_PATH))
    assert model.nq == 6 and model.nu == 6
    ep, eo = _errors(_mj_site_poses(model, "flange", Q), T_DH)
    assert ep < 1e-9 and eo < 1e-9, (ep, eo)


def test_mjcf_bodies_are_turned_dh_frames():
    """Body i frame = DH frame i-1 turned by q_i (the documented choice)."""
    model = mujoco.MjModel.from_xml_path(str(G.MJCF_PATH))
    data = mujoco.MjData(model)
    for q in Q[:20]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        F = K.link_frames(q, xp=np)
        for i, name in enumerate(G.LINK_NAMES):
            B = F[i] @ K.dh_transform(q[i], 0.0, 0.0, 1.0, 0.0, xp=np)
            b = model.body(name).id
            np.testing.assert_allclose(data.xpos[b], B[:3, 3], atol=1e-12)
            np.testing.assert_allclose(data.xmat[b].reshape(3, 3), B[:3, :3], atol=1e-12)


def test_joint_limits():
    model = mujoco.MjModel.from_xml_path(str(G.MJCF_PATH))
    lim = np.array([2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    np.testing.assert_allclose(model.jnt_range, np.stack([-lim, lim], -1))
    assert model.jnt_limited.all()


def test_inertias_as_published():
    """Masses, COMs (DH frame i) and inertia eigenvalues as compiled by MuJoCo."""
    model = mujoco.MjModel.from_xml_path(str(G.MJCF_PATH))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, 6)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    F = K.link_frames(q, xp=np)
    masses = [7.369, 13.051, 3.989, 2.1, 1.98, 0.615]
    for i, name in enumerate(G.LINK_NAMES):
        b = model.body(name).id
        assert model.body_mass[b] == pytest.approx(masses[i], abs=1e-12)
        com_world = F[i + 1][:3, :3] @ np.asarray(G.LINK_COM[i]) + F[i + 1][:3, 3]
        np.testing.assert_allclose(data.xipos[b], com_world, atol=1e-12)
        ixx, iyy, izz, ixy, ixz, iyz = G.LINK_INERTIA[i]
        I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        np.testing.assert_allclose(np.sort(model.body_inertia[b]), np.linalg.eigvalsh(I),
                                   atol=1e-12)
        # inertia about the COM in world axes
        R = data.ximat[b].reshape(3, 3)
        Iw = R @ np.diag(model.body_inertia[b]) @ R.T
        Rdh = F[i + 1][:3, :3]
        np.testing.assert_allclose(Iw, Rdh @ I @ Rdh.T, atol=1e-12)
    assert model.body_subtreemass[model.body("base").id] > sum(masses) - 1e-9


def test_urdf_in_mujoco_matches_dh():
    """MuJoCo's URDF importer (float64) on the generated URDF; the fixed flange link is
    merged into wrist_3_link, whose frame is DH frame 5 turned by q6."""
    model = mujoco.MjModel.from_xml_string(G.URDF_PATH.read_text())
    data = mujoco.MjData(model)
    b = model.body("wrist_3_link").id
    Tz = np.eye(4)
    Tz[2, 3] = K.UR10E_D[5]
    T = np.zeros((N_Q, 4, 4))
    for k, q in enumerate(Q):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = data.xmat[b].reshape(3, 3), data.xpos[b]
        T[k] = B @ Tz
    ep, eo = _errors(T, T_DH)
    assert ep < 1e-9 and eo < 1e-9, (ep, eo)
    assert model.body_mass[1:].sum() == pytest.approx(sum(G.LINK_MASS))


def _torch():
    torch = pytest.importorskip("torch")
    pk = pytest.importorskip("pytorch_kinematics")
    return torch, pk


def test_urdf_pytorch_kinematics():
    """pytorch-kinematics parses URDF origins in float32, so agreement is ~3e-8 m."""
    torch, pk = _torch()
    chain = pk.build_chain_from_urdf(G.URDF_PATH.read_text()).to(dtype=torch.float64)
    assert chain.get_joint_parameter_names() == list(G.JOINT_NAMES)
    fk = chain.forward_kinematics(torch.tensor(Q, dtype=torch.float64))
    T = fk["flange"].get_matrix().numpy()
    ep, eo = _errors(T, T_DH)
    assert ep < 1e-7 and eo < 1e-7, (ep, eo)


def test_mjcf_pytorch_kinematics():
    torch, pk = _torch()
    import pytorch_kinematics.mjcf as pkm

    # DEPENDENCIES.md: pytorch-kinematics 0.10.0 keys JOINT_TYPE_MAP by numpy ints
    pkm.JOINT_TYPE_MAP = {int(k): v for k, v in pkm.JOINT_TYPE_MAP.items()}
    chain = pk.build_chain_from_mjcf(G.MJCF_PATH.read_text()).to(dtype=torch.float64)
    fk = chain.forward_kinematics(torch.tensor(Q, dtype=torch.float64))
    T = fk["flange"].get_matrix().numpy()
    ep, eo = _errors(T, T_DH)
    assert ep < 1e-7 and eo < 1e-7, (ep, eo)


def test_two_prefixed_arms_in_one_scene():
    from jaxgrasp.model.frames import base_transform

    xyz_l, rpy_l = np.array([-0.75, 0.0, 0.0]), np.zeros(3)
    xyz_r, rpy_r = np.array([0.75, 0.1, 0.05]), np.array([0.0, 0.0, np.pi])
    quat_r = np.array([np.cos(np.pi / 2), 0.0, 0.0, np.sin(np.pi / 2)])
    body = (G.mjcf_arm("left_", pos=xyz_l) + G.mjcf_arm("right_", pos=xyz_r, quat=quat_r,
                                                        collision=False))
    act = G.mjcf_actuators("left_") + G.mjcf_actuators("right_", kind="velocity", kv=100.0)
    xml = G.mjcf_scene(body, act, model="dual")
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.nq == 12 and model.nu == 12
    ql, qr = Q[:20], Q[20:40]
    Bl = np.asarray(base_transform(jnp.asarray(xyz_l), jnp.asarray(rpy_l)))
    Br = np.asarray(base_transform(jnp.asarray(xyz_r), jnp.asarray(rpy_r)))
    data = mujoco.MjData(model)
    for a, b in zip(ql, qr):
        data.qpos[:6], data.qpos[6:] = a, b
        mujoco.mj_kinematics(model, data)
        for site, B, q in (("left_flange", Bl, a), ("right_flange", Br, b)):
            sid = model.site(site).id
            T = B @ K.forward_kinematics(q, xp=np)
            np.testing.assert_allclose(data.site_xpos[sid], T[:3, 3], atol=1e-9)
            np.testing.assert_allclose(data.site_xmat[sid].reshape(3, 3), T[:3, :3], atol=1e-9)
    # only the left arm has collision geoms
    names = [model.geom(g).name for g in range(model.ngeom)]
    assert any(n.startswith("left_") and "collision" in n for n in names)
    assert not any(n.startswith("right_") and "collision" in n for n in names)
    with pytest.raises(ValueError):
        G.mjcf_actuators("x_", kind="torque")


@pytest.mark.skipif(not MENAGERIE.exists(), reason="needs ../shared/menagerie")
def test_against_menagerie():
    """Menagerie's UR10e (independent, from ROS-Industrial's description) rounds the link
    offsets to the millimetre and puts attachment_site 0.1 m past the wrist 3 joint
    (PROVENANCE.md). With those rounded numbers in our DH formula the sites agree to 1e-9;
    against the exact DH table the orientation still agrees to 1e-9 (it does not depend
    on lengths) and the position differs by the rounding, < 20 mm."""
    model = mujoco.MjModel.from_xml_path(str(MENAGERIE))
    T_men = _mj_site_poses(model, "attachment_site", Q)
    a_r = (0.0, -0.613, -0.571, 0.0, 0.0, 0.0)
    d_r = (0.181, 0.0, 0.0, 0.174, 0.12, 0.1)
    T_r = np.empty_like(T_men)
    for k, q in enumerate(Q):
        T = np.eye(4)
        for i in range(6):
            T = T @ K.dh_transform(q[i], a_r[i], d_r[i], K._CA[i], K._SA[i], xp=np)
        T_r[k] = T
    ep, eo = _errors(T_men, T_r)
    assert ep < 1e-9 and eo < 1e-9, (ep, eo)
    ep, eo = _errors(T_men, T_DH)
    assert eo < 1e-9, eo
    assert 5e-3 < ep < 0.02, ep

"""The simulated cell: two UR10e arms with pads and a free box, as one MuJoCo scene.

:func:`scene_xml` composes an MJCF document from jaxgrasp's own UR10e description
(:mod:`jaxgrasp.model.description.generate`), placed at the scenario's bases (URDF rpy), with

- a **pad** body on each flange (frame = DH frame 6): a visual disc of radius
  ``pad_radius`` and thickness ``pad_offset``, and for contact a ring of ``n_spheres``
  small spheres of radius ``sphere_radius`` whose tops lie in the pad plane z = pad_offset
  (MJX has no cylinder-box collision, and its box-box pads returned duplicate contacts and slipped). The
  ring radius defaults to (2/3) R: sliding friction on that ring gives the torsional limit
  (2/3) mu R |f_N| of a uniformly pressed disc (eq. 15), so the torsion capacity of the
  simulated pad is the model's one; the per-contact torsional coefficient is the tiny one
  of a sphere's contact patch;
- a site ``{side}tcp`` at the pad centre (the contact centre E_j when the pad touches the
  box), tool axes, carrying a force, a torque and an accelerometer sensor (the wrist F/T
  sensor and the tool's IMU): the force of the pad on the box is f - m_pad a (pad frame),
  the torque about E_j is read directly (the pad's centre of mass is at the site);
- a **free box** ``box``: body frame at the geometric centre C with the axes of F_b, geom
  extents ``size``, centre of mass at B = C + [0, e_y, -e_x] (F_b coordinates), so that the
  face centres are E_j = B + R R_BL r_BE_j (docs/model.md, eq. 16), and the uniform-density
  inertia of docs/model.md, Theta_b = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2), about B;
- contacts only between pad spheres and the box (explicit ``<pair>`` elements), with the
  **true** friction ``mu_true``, condim 4 (torsion on), elliptic cone, ``impratio`` 10,
  ``solref`` (0.004, 1) for the normal rows, ``solreffriction`` (0.002, 1) for the friction
  rows and ``solimp`` (0.9, 0.95, 0.001) (DEPENDENCIES.md: default contacts let a held box
  creep ~15 mm in 2 s). Why these: MuJoCo's friction rows are velocity-level soft
  constraints, a_ref = -b v_T with b = 2 / (d_max t_c) and no position term, so any
  acceleration error a_e of the contact (the J_dot q_dot terms MuJoCo leaves out, the
  time discretisation) becomes a steady sliding v_T = a_e / b that integrates into a
  permanent drift of the box on the pads while the arms move, *whatever mu is* (3D1 const:
  1.06 mm over the motion at mu = 0.53 and at mu = 3.0 alike with t_c = 4 ms, 2.5 mm with
  8 ms, 0.36 mm with 2 ms = 2 steps, the smallest stable time constant). The stiff normal
  impedance (0.99, 0.999) of the first probe made the squeeze chatter in motion (all 16
  contacts lost for one step, 5-20 times per rollout, each letting the box drop ~10 um)
  with micrometre penetrations; d_min = 0.9 gives ~10x deeper, smooth contacts at a static
  creep of ~0.02 mm/s;
- position servos on every joint (kp, kv), fed with ``q_ref + (kv / kp) q_dot_ref`` so the
  joint torque is kp (q_ref - q) + kv (q_dot_ref - q_dot), joint torque limits as force
  ranges, and gravity compensation of the arm links (like the UR controller's model
  feed-forward); 2 ms time step, ``implicitfast``.

:func:`build_model` compiles it; :class:`SceneIndex` holds the ids and addresses the
rollout needs; :func:`place` sets an initial state; :func:`set_box_params` changes the true
friction, mass and COM offset of a compiled model in place (C MuJoCo) and
:func:`box_param_fields` gives the same fields as arrays (for MJX, vmappable).
"""

from __future__ import annotations

import dataclasses
import re
from typing import Sequence

import mujoco
import jax.numpy as jnp
import numpy as np

from jaxgrasp.model import frames
from jaxgrasp.model.description.generate import (
    JOINT_EFFORT,
    JOINT_NAMES,
    JOINT_RANGE,
    mjcf_arm,
    mjcf_scene,
)
from jaxgrasp.model.kinematics import UR10E_D

SIDES = ("l_", "r_")
"""Name prefixes of the left and right arm."""


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Contact, pad and servo settings of the simulated cell (host-side, static)."""

    timestep: float = 0.001
    """s, simulation step. 1 ms: at 2 ms the stiff pad contacts, the pad springs and the
    servos interact badly in fast motions (contact losses, creep); the controller still
    runs at 500 Hz (``RolloutConfig.control_dt``)."""
    integrator: str = "implicitfast"
    """MuJoCo integrator."""
    eulerdamp: bool = True
    """with the Euler integrator: joint damping implicit (MuJoCo's default)."""
    arm_damping: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """N m s/rad, passive joint damping of the arm joints (none: see ``kv``)."""
    armature: float = 0.1
    """kg m^2, reflected rotor inertia of every arm joint."""
    n_spheres: int = 8
    """number of contact spheres on each pad ring."""
    sphere_radius: float = 0.004
    """m, radius of each contact sphere."""
    ring_radius: float | None = None
    """m, radius of the ring of sphere centres; None: (2/3) pad_radius (see module doc)."""
    torsion_patch: float = 0.001
    """m, contact-patch radius of one sphere: per-contact torsional coefficient
    (2/3) mu_true torsion_patch."""
    condim: int = 4
    """contact dimensionality (4: tangential + torsional friction)."""
    solref: tuple[float, float] = (0.004, 1.0)
    """contact solref of the normal rows (time constant s, damping ratio)."""
    solreffriction: tuple[float, float] | None = (0.002, 1.0)
    """solref of the friction rows; None: same as ``solref``. The time constant sets the
    mu-independent drift of a held box in motion (module docstring): 2 steps, the
    smallest MuJoCo accepts."""
    solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)
    """contact solimp (dmin, dmax, width m); (0.99, 0.999, 0.001) chatters in motion."""
    impratio: float = 10.0
    """ratio of frictional to normal constraint impedance (elliptic cones)."""
    tolerance: float = 1e-10
    """constraint solver tolerance."""
    iterations: int = 100
    """constraint solver iterations."""
    ls_iterations: int = 50
    """line-search iterations."""
    kp: tuple[float, ...] = (6.0e4, 6.0e4, 3.0e4, 1.2e4, 1.2e4, 1.2e4)
    """N m / rad, joint position-servo gains."""
    kv: tuple[float, ...] = (200.0, 200.0, 100.0, 40.0, 40.0, 40.0)
    """N m s / rad, joint velocity-servo gains. Kept low: ``implicitfast`` integrates
    damping implicitly after the contact solve, which lets held objects creep in
    proportion to the damping of the bodies in contact (10x these gains: ~2 mm over a
    3D1 motion even at mu = 2)."""
    gravcomp: bool = False
    """passive gravity compensation of the arm links (off: the rollout's torque
    feed-forward carries gravity)."""
    arm_collision: bool = False
    """arm link capsules collide with each other and the box (slow in MJX)."""
    pad_compliant: bool = True
    """mount the pad skin on springs (normal slide and two tilt hinges), like a rubber pad:
    stiff contacts alone hold a box only on micrometre penetrations, so any tracking error
    of the arms makes the squeeze chatter or let go."""
    pad_stiffness: float = 5.0e4
    """N/m, normal stiffness of the pad (0.5 mm at 25 N)."""
    pad_damping: float = 200.0
    """N s/m, normal damping of the pad."""
    pad_tilt: bool = True
    """with ``pad_compliant``: also the two tilt hinges (else the skin only slides)."""
    pad_tilt_stiffness: float = 30.0
    """N m/rad, tilt stiffness of the pad (about pad_stiffness R^2 / 4 for R = 5 cm)."""
    pad_tilt_damping: float = 0.2
    """N m s/rad, tilt damping."""
    pad_tilt_armature: float = 1e-4
    """kg m^2, added inertia of the tilt hinges (stability at 2 ms)."""
    pad_mass: float = 0.5
    """kg, mass of the pad skin (0.2 kg lets the 2 ms step go unstable with the slide
    spring). The wrench sensors sit behind it; the rollout removes its weight and inertia
    with the accelerometer at the pad centre (payload compensation)."""
    standoff: float = 1e-5
    """m, the box faces sit this far inside the pad planes at the start (half-extent a/2 -
    standoff): MJX's constraint solver returns NaN when it starts from contacts at exactly
    zero distance in exact equilibrium; the squeeze-up closes the gap."""
    margin: float = 0.0
    """m, contact margin (= gap: contacts are detected within it but act only on touch)."""


def _f(x: float) -> str:
    x = float(x)
    return repr(0.0 if x == 0.0 else x)


def _v(xs) -> str:
    return " ".join(_f(x) for x in np.asarray(xs, dtype=float).ravel())


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=float).ravel())
    return q


def base_poses(scn) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R, p) of the left and right robot bases in F_0 (URDF rpy, docs/model.md)."""
    out = []
    for xyz, rpy in ((scn.left_base_xyz, scn.left_base_rpy),
                     (scn.right_base_xyz, scn.right_base_rpy)):
        out.append((np.asarray(frames.rotation_rpy(jnp.asarray(rpy))), np.asarray(xyz, float)))
    return out


def ring_radius(scn, cfg: SceneConfig) -> float:
    """m, radius of the circle of sphere centres."""
    return float(cfg.ring_radius if cfg.ring_radius is not None
                 else 2.0 / 3.0 * float(scn.pad_radius))


def box_inertia(mass: float, size: Sequence[float] | np.ndarray) -> np.ndarray:
    """(3,) kg m^2, diag of Theta_b = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2)."""
    a, b, c = (float(x) for x in size)
    return float(mass) / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def com_in_box(com_offset: Sequence[float] | np.ndarray) -> np.ndarray:
    """(3,) m, COM B relative to the geometric centre C in F_b: [0, e_y, -e_x]."""
    ex, ey = (float(x) for x in com_offset)
    return np.array([0.0, ey, -ex])


def _pad_body(prefix: str, scn, cfg: SceneConfig) -> str:
    """Pad on the flange: a visual disc and, at the pad plane z = pad_offset, the pad skin
    carrying the contact spheres and the tcp site; with ``pad_compliant`` the skin is
    mounted on a slide (normal) and two hinges (tilt about the tool x, y axes, through the
    pad centre) with springs, like a rubber pad; otherwise it is rigid."""
    R, t = float(scn.pad_radius), float(scn.pad_offset)
    rs, rho = cfg.sphere_radius, ring_radius(scn, cfg)
    mp = cfg.pad_mass
    L = [f'<body name="{prefix}pad" pos="0 0 {_f(UR10E_D[5])}">',
         f'  <geom name="{prefix}pad_visual" type="cylinder" fromto="0 0 0 0 0 {_f(t - 0.002)}" '
         f'size="{_f(R)}" rgba="0.15 0.15 0.15 0.6" group="1" contype="0" conaffinity="0" '
         'mass="0"/>',
         f'  <body name="{prefix}pad_skin" pos="0 0 {_f(t)}">',
         f'    <inertial pos="0 0 0" mass="{_f(mp)}" '
         f'diaginertia="{_v([mp * R * R / 4, mp * R * R / 4, mp * R * R / 2])}"/>']
    if cfg.pad_compliant and cfg.pad_tilt:
        kt, ct = cfg.pad_tilt_stiffness, cfg.pad_tilt_damping
        for ax, nm in (("1 0 0", "tilt_x"), ("0 1 0", "tilt_y")):
            L.append(f'    <joint name="{prefix}pad_{nm}" type="hinge" axis="{ax}" '
                     f'stiffness="{_f(kt)}" damping="{_f(ct)}" armature="{_f(cfg.pad_tilt_armature)}" '
                     'limited="false"/>')
    if cfg.pad_compliant:
        L.append(f'    <joint name="{prefix}pad_z" type="slide" axis="0 0 1" '
                 f'stiffness="{_f(cfg.pad_stiffness)}" damping="{_f(cfg.pad_damping)}" '
                 'limited="false"/>')
    L.append(f'    <geom name="{prefix}pad_skin_visual" type="cylinder" fromto="0 0 -0.002 0 0 0" '
             f'size="{_f(R)}" rgba="0.1 0.1 0.1 1" group="1" contype="0" conaffinity="0" mass="0"/>')
    for k in range(cfg.n_spheres):
        a = 2.0 * np.pi * k / cfg.n_spheres
        L.append(f'    <geom name="{prefix}pad_s{k}" type="sphere" size="{_f(rs)}" '
                 f'pos="{_v([rho * np.cos(a), rho * np.sin(a), -rs])}" '
                 'rgba="0.9 0.3 0.1 1" contype="0" conaffinity="0" mass="0"/>')
    L.append(f'    <site name="{prefix}tcp" pos="0 0 0" size="0.004" rgba="1 0 0 1"/>')
    L += ["  </body>", "</body>"]
    return "\n".join(L)


def _arm(prefix: str, scn, cfg: SceneConfig, R_b: np.ndarray, p_b: np.ndarray) -> str:
    xml = mjcf_arm(prefix, pos=p_b, quat=_quat(R_b), collision=cfg.arm_collision,
                   damping=cfg.arm_damping, armature=cfg.armature, indent=4)
    if cfg.gravcomp:
        xml = xml.replace(f'<body name="{prefix}', f'<body gravcomp="1" name="{prefix}')
    site = f'<site name="{prefix}flange"'
    lines = xml.split("\n")
    i = next(k for k, ln in enumerate(lines) if site in ln)
    indent = re.match(r"\s*", lines[i]).group(0)
    pad = "\n".join(indent + ln for ln in _pad_body(prefix, scn, cfg).split("\n"))
    lines.insert(i + 1, pad)
    return "\n".join(lines)


def _actuators(prefix: str, cfg: SceneConfig) -> str:
    out = []
    for i, jn in enumerate(JOINT_NAMES):
        lim = JOINT_RANGE[i] + 0.5
        out.append(f'    <position name="{prefix}{jn[:-len("_joint")]}" joint="{prefix}{jn}" '
                   f'kp="{_f(cfg.kp[i])}" kv="{_f(cfg.kv[i])}" ctrlrange="{_f(-lim)} {_f(lim)}" '
                   f'forcerange="{_f(-JOINT_EFFORT[i])} {_f(JOINT_EFFORT[i])}"/>')
    return "\n".join(out)


def _box_body(scn, mass: float, com_offset, cfg: SceneConfig) -> str:
    half = 0.5 * np.asarray(scn.size, dtype=float)
    half[0] -= cfg.standoff
    I = box_inertia(mass, np.asarray(scn.size))
    return "\n".join([
        '    <body name="box" pos="0 0 1">',
        '      <freejoint name="box_free"/>',
        f'      <inertial pos="{_v(com_in_box(com_offset))}" mass="{_f(mass)}" '
        f'diaginertia="{_v(I)}"/>',
        f'      <geom name="box" type="box" size="{_v(half)}" rgba="0.76 0.6 0.42 1" '
        'contype="0" conaffinity="0" mass="0"/>',
        '      <site name="box_centre" size="0.005"/>',
        "    </body>",
    ])


def _pairs(mu: float, cfg: SceneConfig) -> str:
    tors = 2.0 / 3.0 * mu * cfg.torsion_patch
    fr = _v([mu, mu, tors, 0.0, 0.0])
    L = []
    srf = "" if cfg.solreffriction is None else f' solreffriction="{_v(cfg.solreffriction)}"'
    for p in SIDES:
        for k in range(cfg.n_spheres):
            L.append(f'    <pair name="{p}c{k}" geom1="{p}pad_s{k}" geom2="box" '
                     f'condim="{cfg.condim}" friction="{fr}" solref="{_v(cfg.solref)}" '
                     f'solimp="{_v(cfg.solimp)}"{srf} margin="{_f(cfg.margin)}" gap="{_f(cfg.margin)}"/>')
    return "\n".join(L)


def scene_xml(scn, mu_true: float | None = None, *, mass: float | None = None,
              com_offset: Sequence[float] | np.ndarray | None = None,
              cfg: SceneConfig = SceneConfig()) -> str:
    """MJCF text of the cell for scenario ``scn`` (module docstring).

    ``mu_true`` (default ``scn.mu``): friction coefficient of every pad-box contact;
    ``mass``, ``com_offset``: true box mass (kg) and [e_x, e_y] (m), default the scenario's.
    The box is placed at (0, 0, 1); :func:`place` puts it at the path start.
    """
    mu = float(scn.mu if mu_true is None else mu_true)
    m = float(scn.mass if mass is None else mass)
    com = np.asarray(scn.com_offset if com_offset is None else com_offset, dtype=float)
    if mu <= 0 or m <= 0:
        raise ValueError(f"mu_true and mass must be > 0, got mu_true={mu}, mass={m}")
    bodies = [_arm(p, scn, cfg, R, x) for p, (R, x) in zip(SIDES, base_poses(scn))]
    bodies.append(_box_body(scn, m, com, cfg))
    bodies.insert(0, '    <light pos="0 -1 3" dir="0 0.3 -1" directional="true"/>\n'
                     '    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.9 0.9 0.9 1" '
                     'contype="0" conaffinity="0"/>')
    act = "\n".join(_actuators(p, cfg) for p in SIDES)
    option = (f'<option timestep="{_f(cfg.timestep)}" integrator="{cfg.integrator}" '
              f'cone="elliptic" impratio="{_f(cfg.impratio)}" tolerance="{_f(cfg.tolerance)}" '
              f'iterations="{cfg.iterations}" ls_iterations="{cfg.ls_iterations}"/>')
    sensors = "\n".join(f'    <force name="{p}force" site="{p}tcp"/>\n'
                        f'    <torque name="{p}torque" site="{p}tcp"/>\n'
                        f'    <accelerometer name="{p}accel" site="{p}tcp"/>' for p in SIDES)
    flag = "" if cfg.eulerdamp else '  <option><flag eulerdamp="disable"/></option>\n'
    extra = (flag + "  <visual><global offwidth=\"1280\" offheight=\"720\"/></visual>\n"
             f"  <contact>\n{_pairs(mu, cfg)}\n  </contact>\n"
             f"  <sensor>\n{sensors}\n  </sensor>")
    return mjcf_scene("\n".join(bodies), act, model=f"jaxgrasp_cell_{scn.name}",
                      option=option, extra=extra)


def build_model(scn, mu_true: float | None = None, *, mass: float | None = None,
                com_offset: Sequence[float] | np.ndarray | None = None,
                cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
    """Compiled MjModel of :func:`scene_xml`."""
    return mujoco.MjModel.from_xml_string(
        scene_xml(scn, mu_true, mass=mass, com_offset=com_offset, cfg=cfg))


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Ids and addresses in a compiled cell model (numpy int arrays, [left, right])."""

    qpos_arm: np.ndarray
    """(2, 6) qpos addresses of the arm joints."""
    dof_arm: np.ndarray
    """(2, 6) dof addresses of the arm joints."""
    qpos_box: int
    """first qpos address of the box free joint (3 position + 4 quaternion)."""
    dof_box: int
    """first dof address of the box free joint."""
    box_body: int
    """id of the box body."""
    box_geom: int
    """id of the box geom."""
    tcp_site: np.ndarray
    """(2,) ids of the tcp sites (pad centres)."""
    flange_site: np.ndarray
    """(2,) ids of the flange sites (DH frame 6)."""
    pad_geoms: np.ndarray
    """(2, n_spheres) contact sphere geom ids."""
    sensor_adr: np.ndarray
    """(2, 3) sensordata addresses of [force, torque, accelerometer] of each pad."""
    actuator: np.ndarray
    """(2, 6) actuator ids."""
    pair_ids: np.ndarray
    """(2 n_spheres,) contact pair ids."""
    pad_body: np.ndarray
    """(2,) ids of the pad skin bodies (the bodies of the tcp sites)."""
    pad_mass: np.ndarray
    """(2,) kg, masses of the pad skins (payload behind the sensors)."""


def scene_index(model: mujoco.MjModel) -> SceneIndex:
    """Look up the :class:`SceneIndex` of a compiled cell."""
    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def oid(kind, name):
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise KeyError(f"{name} not in the model")
        return i

    joints = np.array([[jid(p + jn) for jn in JOINT_NAMES] for p in SIDES])
    box_j = jid("box_free")
    n_sph = sum(1 for g in range(model.ngeom)
                if re.fullmatch(r"l_pad_s\d+", mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""))
    sens = np.array([[model.sensor_adr[oid(mujoco.mjtObj.mjOBJ_SENSOR, p + k)]
                      for k in ("force", "torque", "accel")] for p in SIDES])
    return SceneIndex(
        qpos_arm=model.jnt_qposadr[joints], dof_arm=model.jnt_dofadr[joints],
        qpos_box=int(model.jnt_qposadr[box_j]), dof_box=int(model.jnt_dofadr[box_j]),
        box_body=oid(mujoco.mjtObj.mjOBJ_BODY, "box"), box_geom=oid(mujoco.mjtObj.mjOBJ_GEOM, "box"),
        tcp_site=np.array([oid(mujoco.mjtObj.mjOBJ_SITE, p + "tcp") for p in SIDES]),
        flange_site=np.array([oid(mujoco.mjtObj.mjOBJ_SITE, p + "flange") for p in SIDES]),
        pad_geoms=np.array([[oid(mujoco.mjtObj.mjOBJ_GEOM, f"{p}pad_s{k}") for k in range(n_sph)]
                            for p in SIDES]),
        sensor_adr=sens,
        actuator=np.array([[oid(mujoco.mjtObj.mjOBJ_ACTUATOR, p + jn[:-len("_joint")])
                            for jn in JOINT_NAMES] for p in SIDES]),
        pair_ids=np.arange(model.npair),
        pad_body=np.array([oid(mujoco.mjtObj.mjOBJ_BODY, p + "pad_skin") for p in SIDES]),
        pad_mass=np.array([model.body_mass[oid(mujoco.mjtObj.mjOBJ_BODY, p + "pad_skin")]
                           for p in SIDES]),
    )


def box_centre_pose(scn, r: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(7,) free-joint qpos [C, quat] of the box whose nominal COM is at r with rotation R.

    C = r - R [0, e_y, -e_x] with the scenario's (planned) COM offset.
    """
    R = np.asarray(R, dtype=float)
    C = np.asarray(r, dtype=float) - R @ com_in_box(np.asarray(scn.com_offset))
    return np.concatenate([C, _quat(R)])


def place(model: mujoco.MjModel, data: mujoco.MjData, scn, q_left, q_right, r0, R0,
          idx: SceneIndex | None = None) -> None:
    """Initial state: arms at q_left, q_right (servos holding them), box at (r0, R0), at rest."""
    idx = idx or scene_index(model)
    mujoco.mj_resetData(model, data)
    for j, q in enumerate((q_left, q_right)):
        data.qpos[idx.qpos_arm[j]] = np.asarray(q, dtype=float)
        data.ctrl[idx.actuator[j]] = np.asarray(q, dtype=float)
    data.qpos[idx.qpos_box:idx.qpos_box + 7] = box_centre_pose(scn, r0, R0)
    mujoco.mj_forward(model, data)


def box_param_fields(model: mujoco.MjModel, scn, mu_true, mass, com_offset,
                     cfg: SceneConfig = SceneConfig(), xp=np) -> dict:
    """Model fields that change with the true mu, mass (kg) and COM offset [e_x, e_y] (m).

    Returns arrays for ``pair_friction``, ``body_mass``, ``body_inertia``, ``body_ipos``,
    ``body_subtreemass`` and ``body_invweight0`` (box row: [1/m, tr(Theta_b^-1)/3], the
    values ``mj_setConst`` gives a free body). ``xp=jax.numpy`` gives traceable arrays for
    MJX (``mjx_model.replace(**fields)`` under ``vmap``).
    """
    idx = scene_index(model)
    b = idx.box_body
    mu = xp.asarray(mu_true, dtype=xp.float64)
    m = xp.asarray(mass, dtype=xp.float64)
    com = xp.asarray(com_offset, dtype=xp.float64)
    a_, b_, c_ = (float(x) for x in np.asarray(scn.size))
    I = m / 12.0 * xp.asarray([b_ * b_ + c_ * c_, a_ * a_ + c_ * c_, a_ * a_ + b_ * b_])
    fr = xp.stack([mu, mu, 2.0 / 3.0 * mu * cfg.torsion_patch, 0.0 * mu, 0.0 * mu])
    pair_friction = xp.broadcast_to(fr, (model.npair, 5))
    body_mass = xp.asarray(model.body_mass).at[b].set(m) if xp is not np else _set(model.body_mass, b, m)
    rows = dict(
        body_inertia=I,
        body_ipos=xp.stack([0.0 * com[0], com[1], -com[0]]),
        body_invweight0=xp.stack([1.0 / m, xp.sum(1.0 / I) / 3.0]),
    )
    st = model.body_subtreemass
    world = st[0] - st[b] + m
    if xp is np:
        subtree = _set(_set(st, b, m), 0, world)
    else:
        subtree = xp.asarray(st).at[b].set(m).at[0].set(world)
    out = dict(pair_friction=pair_friction, body_mass=body_mass, body_subtreemass=subtree)
    for k, v in rows.items():
        base = getattr(model, k)
        out[k] = xp.asarray(base).at[b].set(v) if xp is not np else _set(base, b, v)
    return out


def _set(a: np.ndarray, i: int, v) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a[i] = v
    return a


def set_box_params(model: mujoco.MjModel, scn, mu_true, mass, com_offset,
                   cfg: SceneConfig = SceneConfig()) -> None:
    """Change the true friction, box mass and COM offset of a compiled model in place."""
    for k, v in box_param_fields(model, scn, mu_true, mass, com_offset, cfg).items():
        getattr(model, k)[...] = v


__all__ = [
    "SIDES",
    "SceneConfig",
    "SceneIndex",
    "base_poses",
    "ring_radius",
    "box_inertia",
    "com_in_box",
    "scene_xml",
    "build_model",
    "scene_index",
    "box_centre_pose",
    "place",
    "box_param_fields",
    "set_box_params",
]

"""Generate jaxgrasp's own UR10e description (URDF and MJCF) from the DH table.

Run ``python -m jaxgrasp.model.description`` to rewrite ``ur10e.urdf`` and ``ur10e.xml``
next to this file; ``tests/test_description.py`` checks that the committed files equal the
generated text.

Kinematics: the standard-DH table of :mod:`jaxgrasp.model.kinematics` (docs/model.md). Body (link) i
has the frame B_i = F_{i-1} Rz(q_i), i.e. DH frame i-1 turned by its joint, so every joint
is a hinge about the body's own z axis at the body origin, and the fixed DH part
D_i = Tz(d_i) Tx(a_i) Rx(alpha_i) is the pose of body i+1 in body i (position
(a_i, 0, d_i), rotation Rx(alpha_i)). DH frame i is B_i D_i; the flange (DH frame 6) is the
site / link ``flange`` at (0, 0, d6) in ``wrist_3_link``, identical to
``kinematics.forward_kinematics`` up to rounding (~1e-16 m).

Dynamics: link masses, centres of mass and inertia matrices (about the centre of mass,
axes of DH frame i) are Universal Robots' published values for the UR10e, from the table
"DH Parameters for calculations of kinematics and dynamics", Universal Robots support
article (https://www.universal-robots.com/articles/ur/application-installation/
dh-parameters-for-calculations-of-kinematics-and-dynamics/; masses and centres of mass
also in the older FAQ page 45257 "Parameters for calculations of kinematics and
dynamics"). The same masses appear in Universal Robots' ROS description
(UniversalRobots/Universal_Robots_ROS2_Description, config/ur10e/physical_parameters.yaml).
The table gives the inertia matrices to 4 decimals; for link 6 it lists I_xx = 0.0000,
which violates the triangle inequality I_xx + I_zz >= I_yy (MuJoCo rejects it), so I_xx
is set to 0.0004 (the value of I_yy; an earlier, 5-decimal version of the table gives
0.00040, 0.00041, 0.00034). Entries printed as -0.0000 are taken as 0. The base (link 0)
has no published inertia; it is fixed to the world, so none is given.

Geometry: plain cylinders and capsules (no meshes), sized roughly like the real arm; the
upper arm, forearm and wrist 1 are offset along the shoulder-lift axis like the real
robot (0.176 m, 0.039 m, then the DH d4 = 0.17415 m), which does not change the
kinematics. Joint limits +-2 pi (elbow +-pi); velocity limits and joint torques are the
UR10e data-sheet values (120 deg/s for the two size-4 joints, 180 deg/s for the rest;
330, 330, 150, 56, 56, 56 N m).

:func:`mjcf_arm` returns one arm as a ``<body>`` subtree with every name prefixed and no
default classes or assets, so that several copies can be placed into one scene;
:func:`mjcf_actuators` gives the matching actuators and :func:`mjcf_scene` composes a
document.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxgrasp.model.kinematics import UR10E_A, UR10E_ALPHA, UR10E_D

HERE = Path(__file__).resolve().parent
URDF_PATH = HERE / "ur10e.urdf"
"""Committed URDF of one UR10e (base_link = DH frame 0, link ``flange`` = DH frame 6)."""
MJCF_PATH = HERE / "ur10e.xml"
"""Committed MJCF of one UR10e (site ``flange`` = DH frame 6)."""

LINK_NAMES = ("shoulder_link", "upper_arm_link", "forearm_link",
              "wrist_1_link", "wrist_2_link", "wrist_3_link")
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")

LINK_MASS = (7.369, 13.051, 3.989, 2.1, 1.98, 0.615)
"""kg, link masses (Universal Robots, UR10e)."""
LINK_COM = (
    (0.021, 0.0, 0.027),
    (0.38, 0.0, 0.158),
    (0.24, 0.0, 0.068),
    (0.0, 0.007, 0.018),
    (0.0, 0.007, 0.018),
    (0.0, 0.0, -0.026),
)
"""m, centre of mass of link i in DH frame i (Universal Robots, UR10e)."""
LINK_INERTIA = (
    # (ixx, iyy, izz, ixy, ixz, iyz), kg m^2, about the COM, axes of DH frame i
    (0.0341, 0.0353, 0.0216, 0.0, -0.0043, 0.0001),
    (0.0281, 0.7707, 0.7694, 0.0001, -0.0156, 0.0),
    (0.0101, 0.3093, 0.3065, 0.0001, 0.0092, 0.0),
    (0.0030, 0.0022, 0.0026, 0.0, 0.0, -0.0002),
    (0.0030, 0.0022, 0.0026, 0.0, 0.0, -0.0002),
    (0.0004, 0.0004, 0.0003, 0.0, 0.0, 0.0),  # I_xx: see the module docstring
)
"""Inertia matrices of the links (Universal Robots, UR10e; link 6 I_xx corrected)."""

JOINT_RANGE = (2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi)
"""rad, symmetric joint limits |q_i| <= JOINT_RANGE[i]."""
JOINT_VELOCITY = (2 * math.pi / 3, 2 * math.pi / 3, math.pi, math.pi, math.pi, math.pi)
"""rad/s, data-sheet joint speed limits."""
JOINT_EFFORT = (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)
"""N m, joint torque limits."""

SHOULDER_OFFSET = 0.176
"""m, upper-arm offset along the shoulder-lift axis (geometry only)."""
ELBOW_OFFSET = 0.039
"""m, forearm offset along the elbow axis (geometry only; d4 = 0.17415 is the wrist 1)."""

_RGBA = {"blue": "0.49 0.678 0.8 1", "gray": "0.82 0.82 0.82 1", "dark": "0.2 0.2 0.2 1"}


# ---------------------------------------------------------------------------------------
# Numbers and rotations
# ---------------------------------------------------------------------------------------

def _f(x: float | int) -> str:
    """Text of a float rounded to 1e-12 (lengths: pm), -0 written as 0."""
    x = round(float(x), 12)
    if x == 0.0:
        x = 0.0
    return repr(x)


def _v(xs: Sequence[float | int] | np.ndarray) -> str:
    return " ".join(_f(x) for x in xs)


def _rot_x(a: float) -> np.ndarray:
    c, s = round(math.cos(a), 15), round(math.sin(a), 15)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _fixed_part(i: int) -> tuple[tuple[float, float, float], np.ndarray]:
    """D_i = Tz(d_i) Tx(a_i) Rx(alpha_i): position (a_i, 0, d_i) and rotation Rx(alpha_i)."""
    return (UR10E_A[i], 0.0, UR10E_D[i]), _rot_x(UR10E_ALPHA[i])


def _quat_x(a: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of Rx(a), unnormalised for a = +-pi/2 (MuJoCo normalises)."""
    c, s = math.cos(a / 2), math.sin(a / 2)
    if abs(abs(c) - abs(s)) < 1e-15:
        return (1.0, math.copysign(1.0, s * c), 0.0, 0.0)
    return (c, s, 0.0, 0.0)


def link_inertial(i: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), COM (3,) m and inertia (3, 3) kg m^2 of link i in body frame B_i."""
    p, R = _fixed_part(i)
    com = np.asarray(p) + R @ np.asarray(LINK_COM[i])
    ixx, iyy, izz, ixy, ixz, iyz = LINK_INERTIA[i]
    I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return LINK_MASS[i], com, R @ I @ R.T


def _segments(i: int) -> list[tuple[str, tuple[float | int, ...], tuple[float | int, ...], float, str]]:
    """Simple shapes of link i in body frame B_i: (kind, from, to, radius, colour)."""
    d, a = UR10E_D, UR10E_A
    so, eo = SHOULDER_OFFSET, ELBOW_OFFSET
    if i == 0:   # shoulder: pan housing along z, up to the lift axis
        return [("cylinder", (0, 0, 0.02), (0, 0, d[0]), 0.075, "blue"),
                ("cylinder", (0, 0.06, d[0]), (0, -0.08, d[0]), 0.075, "blue")]
    if i == 1:   # upper arm (lift axis = body z)
        return [("cylinder", (0, 0, so - 0.07), (0, 0, so + 0.07), 0.075, "blue"),
                ("capsule", (-0.06, 0, so), (a[1] + 0.06, 0, so), 0.06, "gray")]
    if i == 2:   # forearm from the elbow
        return [("cylinder", (0, 0, eo - 0.06), (0, 0, so + 0.03), 0.06, "blue"),
                ("capsule", (-0.05, 0, eo), (a[2] + 0.05, 0, eo), 0.045, "gray")]
    if i == 3:   # wrist 1 housing, along its axis from the forearm to the wrist 2 axis
        return [("cylinder", (0, 0, eo - 0.04), (0, 0, d[3] + 0.05), 0.05, "blue")]
    if i == 4:   # wrist 2 housing along its axis
        return [("cylinder", (0, 0, -0.05), (0, 0, d[4] - 0.05), 0.046, "blue")]
    # wrist 3 and flange disc
    return [("cylinder", (0, 0, -0.04), (0, 0, d[5] - 0.01), 0.046, "blue"),
            ("cylinder", (0, 0, d[5] - 0.01), (0, 0, d[5]), 0.04, "dark")]


# ---------------------------------------------------------------------------------------
# MJCF
# ---------------------------------------------------------------------------------------

def mjcf_arm(
    prefix: str = "",
    *,
    pos: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    quat: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
    collision: bool = True,
    armature: float = 0.1,
    damping: Sequence[float] | np.ndarray = (10.0, 10.0, 5.0, 2.0, 2.0, 2.0),
    indent: int = 4,
) -> str:
    """One UR10e as an MJCF ``<body>`` subtree for ``<worldbody>``, names prefixed.

    Bodies ``{prefix}base`` (DH frame 0, placed at ``pos``/``quat`` (w, x, y, z) in its
    parent) and ``{prefix}shoulder_link`` ... ``{prefix}wrist_3_link``; hinge joints
    ``{prefix}shoulder_pan_joint`` ... ``{prefix}wrist_3_joint``; site ``{prefix}flange``
    = DH frame 6. Visual geoms (cylinders, group 2) never collide; with ``collision`` the
    links also get capsules (group 3, contype = conaffinity = 1), else none.
    No default classes, assets or compiler settings are needed (angles in radians are
    not used: orientations are quaternions).
    """
    out: list[str] = []
    pad = " " * indent

    def line(depth: int, text: str) -> None:
        out.append(pad + "  " * depth + text)

    line(0, f'<body name="{prefix}base" pos="{_v(pos)}" quat="{_v(quat)}">')
    line(1, f'<geom name="{prefix}base_visual" type="cylinder" fromto="0 0 0 0 0 0.05" '
            f'size="0.075" rgba="{_RGBA["dark"]}" group="2" contype="0" conaffinity="0"/>')
    depth = 1
    for i in range(6):
        if i == 0:
            body_pos, body_quat = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
        else:
            p, _ = _fixed_part(i - 1)
            body_pos, body_quat = p, _quat_x(UR10E_ALPHA[i - 1])
        attrs = f'name="{prefix}{LINK_NAMES[i]}" pos="{_v(body_pos)}"'
        if body_quat != (1.0, 0.0, 0.0, 0.0):
            attrs += f' quat="{_v(body_quat)}"'
        line(depth, f"<body {attrs}>")
        m, com, I = link_inertial(i)
        line(depth + 1, f'<inertial pos="{_v(com)}" mass="{_f(m)}" fullinertia="'
                        f'{_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
        lim = JOINT_RANGE[i]
        line(depth + 1, f'<joint name="{prefix}{JOINT_NAMES[i]}" type="hinge" axis="0 0 1" '
                        f'limited="true" range="{_f(-lim)} {_f(lim)}" '
                        f'armature="{_f(armature)}" damping="{_f(damping[i])}"/>')
        for k, (kind, a, b, r, col) in enumerate(_segments(i)):
            line(depth + 1, f'<geom name="{prefix}{LINK_NAMES[i]}_visual{k}" type="{kind}" '
                            f'fromto="{_v(a)} {_v(b)}" size="{_f(r)}" rgba="{_RGBA[col]}" '
                            f'group="2" contype="0" conaffinity="0"/>')
        if collision:
            for k, (_, a, b, r, _) in enumerate(_segments(i)):
                line(depth + 1, f'<geom name="{prefix}{LINK_NAMES[i]}_collision{k}" '
                                f'type="capsule" fromto="{_v(a)} {_v(b)}" size="{_f(r)}" '
                                f'group="3" contype="1" conaffinity="1"/>')
        depth += 1
    line(depth, f'<site name="{prefix}flange" pos="0 0 {_f(UR10E_D[5])}" size="0.005"/>')
    for d in range(depth - 1, -1, -1):
        line(d, "</body>")
    return "\n".join(out) + "\n"


def mjcf_actuators(
    prefix: str = "",
    *,
    kind: str = "position",
    kp: float = 5000.0,
    kv: float = 500.0,
    indent: int = 4,
) -> str:
    """Actuator lines for one arm: ``position`` servos (gain kp, damping kv, like a PD
    position controller), ``velocity`` servos (gain kv) or ``motor`` (torque), with the
    joint torque limits as force ranges. Names ``{prefix}<joint name without _joint>``.
    """
    pad = " " * indent
    out = []
    for i, jn in enumerate(JOINT_NAMES):
        name = f"{prefix}{jn[:-len('_joint')]}"
        fr = f'forcerange="{_f(-JOINT_EFFORT[i])} {_f(JOINT_EFFORT[i])}"'
        if kind == "position":
            lim = JOINT_RANGE[i]
            out.append(f'{pad}<position name="{name}" joint="{prefix}{jn}" kp="{_f(kp)}" '
                       f'kv="{_f(kv)}" ctrlrange="{_f(-lim)} {_f(lim)}" {fr}/>')
        elif kind == "velocity":
            v = JOINT_VELOCITY[i]
            out.append(f'{pad}<velocity name="{name}" joint="{prefix}{jn}" kv="{_f(kv)}" '
                       f'ctrlrange="{_f(-v)} {_f(v)}" {fr}/>')
        elif kind == "motor":
            out.append(f'{pad}<motor name="{name}" joint="{prefix}{jn}" '
                       f'ctrlrange="{_f(-JOINT_EFFORT[i])} {_f(JOINT_EFFORT[i])}"/>')
        else:
            raise ValueError(f"kind must be 'position', 'velocity' or 'motor', got {kind!r}")
    return "\n".join(out) + "\n"


def mjcf_scene(
    worldbody: str,
    actuators: str = "",
    *,
    model: str = "ur10e",
    option: str = '<option timestep="0.002" integrator="implicitfast"/>',
    extra: str = "",
) -> str:
    """An MJCF document around body and actuator fragments (e.g. two :func:`mjcf_arm`)."""
    parts = [f'<mujoco model="{model}">',
             '  <compiler angle="radian" autolimits="true"/>',
             f"  {option}" if option else None,
             extra.rstrip("\n") if extra else None,
             "  <worldbody>", worldbody.rstrip("\n"), "  </worldbody>"]
    if actuators:
        parts += ["  <actuator>", actuators.rstrip("\n"), "  </actuator>"]
    parts.append("</mujoco>")
    return "\n".join(p for p in parts if p is not None) + "\n"


def ur10e_mjcf() -> str:
    """The committed single-arm MJCF (base at the world origin, position servos)."""
    header = ("<!-- Generated by jaxgrasp.model.description.generate from the UR10e DH table and "
              "Universal Robots' published link masses, centres of mass and inertias. "
              "Do not edit. -->\n")
    return header + mjcf_scene(mjcf_arm(""), mjcf_actuators(""))


# ---------------------------------------------------------------------------------------
# URDF
# ---------------------------------------------------------------------------------------

def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy of a rotation taking +z to the unit vector ``direction`` (axis-aligned)."""
    d = tuple(int(round(x)) for x in direction)
    table = {(0, 0, 1): (0.0, 0.0, 0.0), (0, 0, -1): (math.pi, 0.0, 0.0),
             (1, 0, 0): (0.0, math.pi / 2, 0.0), (-1, 0, 0): (0.0, -math.pi / 2, 0.0),
             (0, 1, 0): (-math.pi / 2, 0.0, 0.0), (0, -1, 0): (math.pi / 2, 0.0, 0.0)}
    return table[d]


def _urdf_shape(kind: str, a, b, r: float) -> tuple[str, str]:
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    mid = 0.5 * (a + b)
    rpy = _rpy_z_to((b - a) / length)
    origin = f'<origin xyz="{_v(mid)}" rpy="{_v(rpy)}"/>'
    if kind == "capsule":   # URDF has no capsule: cylinder over the whole capsule length
        length += 2 * r
    return origin, f'<cylinder radius="{_f(r)}" length="{_f(length)}"/>'


def ur10e_urdf(prefix: str = "") -> str:
    """URDF of one UR10e: ``{prefix}base_link`` = DH frame 0, ``{prefix}flange`` = frame 6."""
    L: list[str] = ['<?xml version="1.0"?>',
                    "<!-- Generated by jaxgrasp.model.description.generate from the UR10e DH table "
                    "and Universal Robots' published link masses, centres of mass and "
                    "inertias. Do not edit. -->",
                    f'<robot name="{prefix}ur10e">']
    for col, rgba in _RGBA.items():
        L.append(f'  <material name="{col}"><color rgba="{rgba}"/></material>')
    L.append(f'  <link name="{prefix}base_link">')
    L.append('    <visual><origin xyz="0 0 0.025" rpy="0 0 0"/><geometry>'
             '<cylinder radius="0.075" length="0.05"/></geometry>'
             '<material name="dark"/></visual>')
    L.append("  </link>")
    parent = f"{prefix}base_link"
    for i in range(6):
        child = f"{prefix}{LINK_NAMES[i]}"
        if i == 0:
            xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            xyz, _ = _fixed_part(i - 1)
            rpy = (UR10E_ALPHA[i - 1], 0.0, 0.0)
        lim = JOINT_RANGE[i]
        L += [f'  <joint name="{prefix}{JOINT_NAMES[i]}" type="revolute">',
              f'    <parent link="{parent}"/>', f'    <child link="{child}"/>',
              f'    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>', '    <axis xyz="0 0 1"/>',
              f'    <limit lower="{_f(-lim)}" upper="{_f(lim)}" '
              f'effort="{_f(JOINT_EFFORT[i])}" velocity="{_f(JOINT_VELOCITY[i])}"/>',
              "  </joint>"]
        m, com, I = link_inertial(i)
        L += [f'  <link name="{child}">', "    <inertial>",
              f'      <origin xyz="{_v(com)}" rpy="0 0 0"/>', f'      <mass value="{_f(m)}"/>',
              f'      <inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" '
              f'iyy="{_f(I[1, 1])}" iyz="{_f(I[1, 2])}" izz="{_f(I[2, 2])}"/>',
              "    </inertial>"]
        for kind, a, b, r, col in _segments(i):
            origin, geom = _urdf_shape(kind, a, b, r)
            L.append(f"    <visual>{origin}<geometry>{geom}</geometry>"
                     f'<material name="{col}"/></visual>')
            L.append(f"    <collision>{origin}<geometry>{geom}</geometry></collision>")
        L.append("  </link>")
        parent = child
    L += [f'  <joint name="{prefix}flange_joint" type="fixed">',
          f'    <parent link="{parent}"/>', f'    <child link="{prefix}flange"/>',
          f'    <origin xyz="0 0 {_f(UR10E_D[5])}" rpy="0 0 0"/>', "  </joint>",
          f'  <link name="{prefix}flange"/>', "</robot>"]
    return "\n".join(L) + "\n"


def write_files(folder: Path | str = HERE) -> tuple[Path, Path]:
    """Write ``ur10e.urdf`` and ``ur10e.xml`` into ``folder``; returns their paths."""
    folder = Path(folder)
    urdf, mjcf = folder / URDF_PATH.name, folder / MJCF_PATH.name
    urdf.write_text(ur10e_urdf())
    mjcf.write_text(ur10e_mjcf())
    return urdf, mjcf


__all__ = [
    "URDF_PATH",
    "MJCF_PATH",
    "LINK_NAMES",
    "JOINT_NAMES",
    "LINK_MASS",
    "LINK_COM",
    "LINK_INERTIA",
    "JOINT_RANGE",
    "JOINT_VELOCITY",
    "JOINT_EFFORT",
    "link_inertial",
    "mjcf_arm",
    "mjcf_actuators",
    "mjcf_scene",
    "ur10e_mjcf",
    "ur10e_urdf",
    "write_files",
]

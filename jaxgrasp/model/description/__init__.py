"""jaxgrasp's own UR10e robot description (URDF, MJCF), generated from the DH table.

The committed files ``ur10e.urdf`` and ``ur10e.xml`` are written by
:mod:`jaxgrasp.model.description.generate` (``python -m jaxgrasp.model.description``); their
flange frame is exactly DH frame 6 of :func:`jaxgrasp.model.kinematics.forward_kinematics`.
"""

from jaxgrasp.model.description.generate import (
    JOINT_NAMES,
    LINK_NAMES,
    MJCF_PATH,
    URDF_PATH,
    mjcf_actuators,
    mjcf_arm,
    mjcf_scene,
    ur10e_mjcf,
    ur10e_urdf,
)

__all__ = [
    "JOINT_NAMES",
    "LINK_NAMES",
    "MJCF_PATH",
    "URDF_PATH",
    "mjcf_actuators",
    "mjcf_arm",
    "mjcf_scene",
    "ur10e_mjcf",
    "ur10e_urdf",
]

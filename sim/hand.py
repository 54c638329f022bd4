"""The Allegro Hand (right), built in code with MjSpec from primitive geometry.

Kinematics and collision sizes are those of the MuJoCo Menagerie ``wonik_allegro``
model (BSD-2, Wonik Robotics Allegro Hand V4), as listed in
``shared/reference/allegro_hand.md``; no file of that model is copied. Lengths in m,
angles in rad, quaternions w x y z.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.constants import ACTUATOR_KP, HAND_DENSITY, JOINT_DAMPING


def euler_to_quat(euler: tuple[float, float, float]) -> np.ndarray:
    """Intrinsic x-y-z Euler angles (MJCF's default sequence) to a unit quaternion."""
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.asarray(euler, dtype=float), "xyz")
    return quat


@dataclass(frozen=True)
class HandMount:
    """Where the palm sits in the world.

    The authors' file gives the palm a quaternion and an Euler angle at once (MuJoCo 4
    refuses that); the Euler values give a working grasp (mujoco4_port_notes.md).
    """

    pos: tuple[float, float, float] = (0.0, 0.0, 0.02)
    euler: tuple[float, float, float] = (1.55, 0.0, 0.0)
    thumb_base_euler: tuple[float, float, float] = (-1.6, 1.5, -1.5)


_LINK_RGBA = {
    "palm": (0.25, 0.25, 0.28, 1.0),
    "base": (0.35, 0.35, 0.38, 1.0),
    "link": (0.55, 0.55, 0.6, 1.0),
    "tip": (0.95, 0.95, 0.95, 1.0),
}

# (body suffix, child pos, joint index, range, box half size, box pos)
_FINGER_LINKS = (
    ("proximal", (0, 0, 0.0164), 1, (-0.196, 1.61), (0.0098, 0.01375, 0.027), (0, 0, 0.027)),
    ("medial", (0, 0, 0.054), 2, (-0.174, 1.709), (0.0098, 0.01375, 0.0192), (0, 0, 0.0192)),
    ("distal", (0, 0, 0.0384), 3, (-0.227, 1.618), (0.0098, 0.01375, 0.008), (0, 0, 0.008)),
)
_FINGER_BASES = {
    "ff": ((0, 0.0435, -0.001542), (0.999048, -0.0436194, 0, 0)),
    "mf": ((0, 0, 0.0007), (1, 0, 0, 0)),
    "rf": ((0, -0.0435, -0.001542), (0.999048, 0.0436194, 0, 0)),
}
_THUMB_LINKS = (
    ("proximal", (-0.027, 0.005, 0.0399), 1, (0, 0, 1), (-0.105, 1.163), (0.0098, 0.01375, 0.00885), (0, 0, 0.00885)),
    ("medial", (0, 0, 0.0177), 2, (0, 1, 0), (-0.189, 1.644), (0.0098, 0.01375, 0.0257), (0, 0, 0.0257)),
    ("distal", (0, 0, 0.0514), 3, (0, 1, 0), (-0.162, 1.719), (0.0098, 0.01375, 0.0157), (0, 0, 0.0157)),
)


def _box(body: mujoco.MjsBody, name: str, half: tuple, pos: tuple, rgba: tuple) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(half),
        pos=list(pos),
        density=HAND_DENSITY,
        rgba=list(rgba),
    )


def _hinge(body: mujoco.MjsBody, name: str, axis: tuple, rng: tuple) -> None:
    body.add_joint(
        name=name,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=list(axis),
        range=list(rng),
        damping=[JOINT_DAMPING, 0.0, 0.0],  # MuJoCo 4: polynomial damping, (d, 0, 0) is linear
    )


def _tip(body: mujoco.MjsBody, name: str, half_length: float, z: float) -> None:
    tip = body.add_body(name=name, pos=[0, 0, 0])
    tip.add_geom(
        name=f"{name}_geom",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.012, half_length, 0],
        pos=[0, 0, z],
        density=HAND_DENSITY,
        rgba=list(_LINK_RGBA["tip"]),
    )


def add_allegro_hand(spec: mujoco.MjSpec, mount: HandMount = HandMount()) -> None:
    """Add the right Allegro Hand (bodies, joints, collision geoms, 16 actuators) to ``spec``."""
    palm = spec.worldbody.add_body(name="palm", pos=list(mount.pos), quat=list(euler_to_quat(mount.euler)))
    palm.explicitinertial = True
    palm.mass = 0.4154
    palm.ipos = [0, 0, 0.0475]
    palm.inertia = [1e-4, 1e-4, 1e-4]
    palm.add_geom(
        name="palm_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.0204, 0.0565, 0.0475],
        pos=[-0.0093, 0, -0.0475],
        rgba=list(_LINK_RGBA["palm"]),
        mass=0,
    )

    for finger, (pos, quat) in _FINGER_BASES.items():
        base = palm.add_body(name=f"{finger}_base", pos=list(pos), quat=list(quat))
        _hinge(base, f"{finger}j0", (0, 0, 1), (-0.47, 0.47))
        _box(base, f"{finger}_base_geom", (0.0098, 0.01375, 0.0082), (0, 0, 0.0082), _LINK_RGBA["base"])
        parent = base
        for suffix, child_pos, j, rng, half, gpos in _FINGER_LINKS:
            link = parent.add_body(name=f"{finger}_{suffix}", pos=list(child_pos))
            _hinge(link, f"{finger}j{j}", (0, 1, 0), rng)
            _box(link, f"{finger}_{suffix}_geom", half, gpos, _LINK_RGBA["link"])
            parent = link
        _tip(parent, f"{finger}_tip", half_length=0.01, z=0.019)

    th_base = palm.add_body(
        name="th_base",
        pos=[-0.0182, 0.019333, -0.045987],
        quat=list(euler_to_quat(mount.thumb_base_euler)),
    )
    _hinge(th_base, "thj0", (-1, 0, 0), (0.263, 1.396))
    _box(th_base, "th_base_geom", (0.0179, 0.017, 0.02275), (-0.0179, 0.009, 0.0145), _LINK_RGBA["base"])
    parent = th_base
    for suffix, child_pos, j, axis, rng, half, gpos in _THUMB_LINKS:
        link = parent.add_body(name=f"th_{suffix}", pos=list(child_pos))
        _hinge(link, f"thj{j}", axis, rng)
        _box(link, f"th_{suffix}_geom", half, gpos, _LINK_RGBA["link"])
        parent = link
    _tip(parent, "th_tip", half_length=0.008, z=0.035)

    for other in ("ff_base", "mf_base", "rf_base", "th_base", "th_proximal"):
        spec.add_exclude(bodyname1="palm", bodyname2=other)

    for joint in spec.joints:
        if joint.name.startswith(("ff", "mf", "rf", "th")) and joint.name[2:4] in ("j0", "j1", "j2", "j3"):
            act = spec.add_actuator(name=f"a_{joint.name}", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=ACTUATOR_KP)
            act.ctrlrange = list(joint.range)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

"""The grasp scene: the hand, one soft object, sensors, and name-resolved indices.

``build_scene`` compiles one (shape, scale, object model) once; per-episode variation
(stiffness, pose jitter) is applied by the pure function ``episode_model`` to a copy of
the compiled model, so no episode ever recompiles.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.constants import FLEXION_JOINTS, HELD_JOINTS, TIMESTEP
from sim.hand import HandMount, add_allegro_hand, euler_to_quat
from sim.objects import (
    DEFAULT_OBJECT_MODEL,
    OBJECT_BODY,
    check_shape,
    check_stiffness,
    get_object_model,
    resolve_scale,
)

# Object centre and yaw per shape, as the authors placed them in front of the palm
# (allegro_hand.md, "Mount and object placement").
OBJECT_PLACEMENT: dict[str, tuple[tuple[float, float, float], float]] = {
    "box": ((0.1, -0.02, 0.02), -0.5),
    "sphere": ((0.1, -0.025, 0.02), 0.0),
    "cylinder": ((0.105, -0.028, 0.02), 0.0),
}


@dataclass(frozen=True)
class Pose:
    """Object pose offset from its nominal placement: position (m) and rotation vector (rad)."""

    dpos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Scene:
    """A compiled scene and the indices every consumer addresses by name."""

    shape: str
    scale: float  # linear factor on the normal size (sim.constants.SIZE_SCALE names three)
    object_model: str
    model: mujoco.MjModel
    flexion_actuators: np.ndarray  # (11,) actuator ids in FLEXION_JOINTS order
    held_actuators: np.ndarray  # (5,) actuator ids in HELD_JOINTS order
    held_ctrl: np.ndarray  # (5,) fixed posture commands
    object_body: int
    base_pos: np.ndarray  # nominal object position
    base_quat: np.ndarray  # nominal object orientation

    def control(self, flexion_cmd: np.ndarray) -> np.ndarray:
        """Full (steps, nu) control array from (steps, 11) flexion commands."""
        ctrl = np.zeros((flexion_cmd.shape[0], self.model.nu))
        ctrl[:, self.flexion_actuators] = flexion_cmd
        ctrl[:, self.held_actuators] = self.held_ctrl
        return ctrl


def _make_spec(shape: str, scale: float, object_model: str, with_object: bool) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = f"allegro_{shape}_x{scale:.6g}_{object_model}" if with_object else "allegro_empty"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.worldbody.add_light(name="key", pos=[0.1, 0.0, 0.6], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_camera(name="front", pos=[0.42, -0.32, 0.22], xyaxes=[0.6, 0.8, 0, -0.3, 0.22, 0.93])
    add_allegro_hand(spec, HandMount())
    if with_object:
        get_object_model(object_model).build(spec, shape, scale)
    for j in FLEXION_JOINTS:
        spec.add_sensor(
            name=f"q_{j}", type=mujoco.mjtSensor.mjSENS_JOINTPOS, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j
        )
    for j in FLEXION_JOINTS:
        spec.add_sensor(
            name=f"qdot_{j}", type=mujoco.mjtSensor.mjSENS_JOINTVEL, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j
        )
    return spec


def build_scene(
    shape: str, size: str | float = "normal", object_model: str = DEFAULT_OBJECT_MODEL, with_object: bool = True
) -> Scene:
    """Compile the hand with one object (cached; treat the model as read-only).

    ``size`` is a name of :data:`sim.constants.SIZES` or a float scale in
    :data:`sim.constants.SCALE_RANGE`; a name and its scale share one compiled scene.
    """
    check_shape(shape)
    return _build_scene(shape, resolve_scale(size), object_model, with_object)


@functools.lru_cache(maxsize=64)
def _build_scene(shape: str, scale: float, object_model: str, with_object: bool) -> Scene:
    spec = _make_spec(shape, scale, object_model, with_object)
    model = spec.compile()
    name2id = functools.partial(mujoco.mj_name2id, model, mujoco.mjtObj.mjOBJ_ACTUATOR)
    pos, yaw = OBJECT_PLACEMENT[shape]
    obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY) if with_object else -1
    base_quat = euler_to_quat((0.0, 0.0, yaw))
    if with_object:
        model.body_pos[obj] = pos
        model.body_quat[obj] = base_quat
    return Scene(
        shape=shape,
        scale=scale,
        object_model=object_model,
        model=model,
        flexion_actuators=np.array([name2id(f"a_{j}") for j in FLEXION_JOINTS]),
        held_actuators=np.array([name2id(f"a_{j}") for j in HELD_JOINTS]),
        held_ctrl=np.array(list(HELD_JOINTS.values())),
        object_body=obj,
        base_pos=np.array(pos, dtype=float),
        base_quat=base_quat,
    )


def episode_model(scene: Scene, k: float, pose: Pose = Pose()) -> mujoco.MjModel:
    """A copy of the scene's model with stiffness k (N/m) and the object moved by ``pose``."""
    model = copy.copy(scene.model)
    if scene.object_body < 0:
        return model
    get_object_model(scene.object_model).set_stiffness(model, check_stiffness(k))
    dq = np.zeros(4)
    mujoco.mju_axisAngle2Quat(dq, *_axis_angle(np.asarray(pose.rotvec, dtype=float)))
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, dq, scene.base_quat)
    model.body_pos[scene.object_body] = scene.base_pos + np.asarray(pose.dpos)
    model.body_quat[scene.object_body] = quat
    return model


def _axis_angle(rotvec: np.ndarray) -> tuple[np.ndarray, float]:
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return rotvec / angle, angle

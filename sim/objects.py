"""Soft objects: shapes, sizes and the object models that realise them.

An object model is anything with ``name``, ``build(spec, shape, scale)`` (adds a fixed
body named :data:`OBJECT_BODY` to the spec, ``scale`` a linear factor on its normal size)
and ``set_stiffness(model, k)`` (writes k into a compiled model in place, no recompile). Models are chosen by name from
:data:`OBJECT_MODELS`; the default is the paper's spring-connected capsule shell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from sim.constants import SCALE_RANGE, SHAPES, SIZE_SCALE, SIZES

OBJECT_BODY = "object"
ELEMENT_PREFIX = "obj_e"
RADIAL_JOINT_PREFIX = "obj_j"
VOLUME_TENDON = "obj_volume"


def check_stiffness(k: float) -> float:
    """Return k as float, or raise if it is not a finite positive stiffness (N/m)."""
    k = float(k)
    if not math.isfinite(k) or k <= 0.0:
        raise ValueError(f"stiffness k={k!r} must be a finite value > 0 N/m")
    return k


def check_shape(shape: str) -> str:
    """Return shape, or raise if it is not one of SHAPES."""
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}")
    return shape


def check_size(size: str) -> str:
    """Return size, or raise if it is not one of SIZES."""
    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}; expected one of {SIZES}")
    return size


def check_scale(scale: float) -> float:
    """Return scale as float, or raise if it is not a finite factor inside SCALE_RANGE."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.integer, np.floating)):
        raise ValueError(f"object scale {scale!r} must be a number (a size name is one of {SIZES})")
    scale = float(scale)
    lo, hi = SCALE_RANGE
    if not math.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"object scale {scale!r} must be a finite value > 0")
    if not lo <= scale <= hi:
        raise ValueError(f"object scale {scale:g} is outside the simulated range [{lo:g}, {hi:g}] (SCALE_RANGE)")
    return scale


def resolve_scale(size: str | float) -> float:
    """The linear scale of a size: a name of SIZES (``"big"`` is 1.08) or a float in SCALE_RANGE."""
    if isinstance(size, str):
        return SIZE_SCALE[check_size(size)]
    return check_scale(size)


def size_label(scale: float) -> str:
    """The name of a scale if it is one of SIZES, else the scale itself (``"x1.037"``)."""
    for name, value in SIZE_SCALE.items():
        if scale == value:
            return name
    return f"x{scale:.4g}"


class ObjectModel(Protocol):
    """What the scene needs from a soft-object model."""

    name: str

    def build(self, spec: mujoco.MjSpec, shape: str, scale: float) -> None:
        """Add the object (a fixed body named ``OBJECT_BODY``) at linear ``scale`` to ``spec``."""

    def set_stiffness(self, model: mujoco.MjModel, k: float) -> None:
        """Set stiffness k (N/m) in a compiled model, in place."""


@dataclass(frozen=True)
class ShellGeometry:
    """Grid of the capsule shell at normal size (paper_setup.md, from the authors' scripts)."""

    count: tuple[int, int, int]
    spacing: float  # m, between grid points
    radius: float  # m, capsule radius (= half-length)
    element_mass: float  # kg


SHELL_GEOMETRY: dict[str, ShellGeometry] = {
    "box": ShellGeometry((6, 5, 8), 0.024, 0.012, 0.625e-3),
    "cylinder": ShellGeometry((6, 6, 8), 0.024, 0.012, 0.521e-3),
    "sphere": ShellGeometry((7, 7, 7), 0.026, 0.013, 0.437e-3),
}

# Radial-joint and volume-tendon equalities (mujoco4_port_notes.md): negative solref gives
# direct stiffness/damping; without the tendon equality the shell diverges within 0.03 s.
_HOLD_SOLREF = (-0.02, -1.0)
_HOLD_SOLIMP = (0.9, 0.9, 0.001, 0.5, 2.0)
_COUPLE_SOLREF = (0.02, 1.0)
_VOLUME_SOLIMP = (0.99, 0.99, 0.001, 0.5, 2.0)
_ELEMENT_DAMPING = 1.0
_OBJECT_RGBA = {
    "cylinder": (0.85, 0.45, 0.25, 1.0),
    "box": (0.25, 0.55, 0.85, 1.0),
    "sphere": (0.35, 0.75, 0.35, 1.0),
}


def shell_points(
    shape: str, count: tuple[int, int, int], spacing: float
) -> list[tuple[tuple[int, int, int], np.ndarray]]:
    """Grid indices and positions of the shell elements, in x-major grid order.

    A grid point is on the shell when any of its indices is at its minimum or maximum.
    ``u = 2 i / (count - 1) - 1`` per axis; boxes place it at ``u * half``, cylinders
    normalise the (x, y) part and scale it by ``max(|u_x|, |u_y|)``, ellipsoids place it
    at ``u / |u| * half`` (the MuJoCo 2.x composite construction).
    """
    check_shape(shape)
    cnt = np.asarray(count)
    half = spacing * (cnt - 1) / 2.0
    points = []
    for ix in range(cnt[0]):
        for iy in range(cnt[1]):
            for iz in range(cnt[2]):
                idx = np.array([ix, iy, iz])
                if not np.any((idx == 0) | (idx == cnt - 1)):
                    continue
                u = 2.0 * idx / (cnt - 1) - 1.0
                if shape == "box":
                    p = u * half
                elif shape == "cylinder":
                    uxy = u[:2]
                    uxy = uxy / np.linalg.norm(uxy) * np.max(np.abs(uxy))
                    p = np.array([uxy[0], uxy[1], u[2]]) * half
                else:
                    p = u / np.linalg.norm(u) * half
                points.append(((ix, iy, iz), p))
    return points


@dataclass(frozen=True)
class CapsuleShell:
    """The paper's object: capsules on radial slide springs, coupled by one volume tendon.

    Each surface element sits on a radial slide joint (stiffness k, damping 1); soft
    equalities hold each joint near 0 and tie it to its +x/+y/+z shell neighbours; one
    fixed tendon over all radial joints (stiffness k) resists a change of volume. Elements
    collide with the hand only.
    """

    name: str = "shell"

    def build(self, spec: mujoco.MjSpec, shape: str, scale: float) -> None:
        """Add the shell of ``shape`` at linear ``scale`` (unit stiffness; see set_stiffness)."""
        check_shape(shape)
        scale = check_scale(scale)
        geo = SHELL_GEOMETRY[shape]
        spacing, r = geo.spacing * scale, geo.radius * scale
        rgba = list(_OBJECT_RGBA[shape])

        body = spec.worldbody.add_body(name=OBJECT_BODY)
        body.add_geom(
            name="obj_core",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[2 * r, 0, 0],
            contype=0,
            conaffinity=1,
            rgba=rgba,
            mass=geo.element_mass,
        )
        points = shell_points(shape, geo.count, spacing)
        index_of = {}
        for n, (idx, p) in enumerate(points):
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, p / np.linalg.norm(p))
            elem = body.add_body(name=f"{ELEMENT_PREFIX}{n}", pos=list(p), quat=list(quat))
            elem.add_geom(
                name=f"{ELEMENT_PREFIX}{n}_geom",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[r, r, 0],
                pos=[0, 0, -2 * r],
                contype=0,
                conaffinity=1,
                mass=geo.element_mass,
                rgba=rgba,
            )
            elem.add_joint(
                name=f"{RADIAL_JOINT_PREFIX}{n}",
                type=mujoco.mjtJoint.mjJNT_SLIDE,
                axis=[0, 0, 1],
                stiffness=[1.0, 0, 0],
                damping=[_ELEMENT_DAMPING, 0, 0],
            )
            index_of[idx] = n

        for n in range(len(points)):
            spec.add_equality(
                type=mujoco.mjtEq.mjEQ_JOINT,
                objtype=mujoco.mjtObj.mjOBJ_JOINT,
                name1=f"{RADIAL_JOINT_PREFIX}{n}",
                solref=list(_HOLD_SOLREF),
                solimp=list(_HOLD_SOLIMP),
            )
        for idx, n in index_of.items():
            for axis in range(3):
                nb = list(idx)
                nb[axis] = min(nb[axis] + 1, geo.count[axis] - 1)
                m = index_of.get(tuple(nb))
                if m is None or m == n:
                    continue
                spec.add_equality(
                    type=mujoco.mjtEq.mjEQ_JOINT,
                    objtype=mujoco.mjtObj.mjOBJ_JOINT,
                    name1=f"{RADIAL_JOINT_PREFIX}{n}",
                    name2=f"{RADIAL_JOINT_PREFIX}{m}",
                    solref=list(_COUPLE_SOLREF),
                    solimp=list(_HOLD_SOLIMP),
                )

        tendon = spec.add_tendon(name=VOLUME_TENDON, stiffness=[1.0, 0, 0], damping=[_ELEMENT_DAMPING, 0, 0])
        for n in range(len(points)):
            tendon.wrap_joint(f"{RADIAL_JOINT_PREFIX}{n}", 1.0)
        spec.add_equality(
            type=mujoco.mjtEq.mjEQ_TENDON,
            objtype=mujoco.mjtObj.mjOBJ_TENDON,
            name1=VOLUME_TENDON,
            solref=list(_HOLD_SOLREF),
            solimp=list(_VOLUME_SOLIMP),
        )

    def set_stiffness(self, model: mujoco.MjModel, k: float) -> None:
        """Write k into every radial joint and the volume tendon."""
        k = check_stiffness(k)
        model.jnt_stiffness[object_joint_ids(model)] = k
        model.tendon_stiffness[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, VOLUME_TENDON)] = k


def object_joint_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the object's joints (the radial slide joints of a shell)."""
    return np.array([j for j in range(model.njnt) if model.joint(j).name.startswith(RADIAL_JOINT_PREFIX)], dtype=int)


OBJECT_MODELS: dict[str, ObjectModel] = {"shell": CapsuleShell()}
DEFAULT_OBJECT_MODEL = "shell"


def get_object_model(name: str) -> ObjectModel:
    """Look up an object model by name."""
    try:
        return OBJECT_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown object model {name!r}; expected one of {sorted(OBJECT_MODELS)}") from None

"""Run grasp episodes: physics in parallel, then observations with delay and noise.

One episode = one compiled scene, a stiffness, a pose offset and the command profile.
Episodes run through ``mujoco.rollout`` one per task on a thread pool (rollout releases
the GIL), so each episode has its own ``MjData`` and its own warning counters: MuJoCo
signals instability by a warning and a silent reset, not by NaN.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from sim.constants import (
    HELD_JOINTS,
    N_DOF,
    OBS_DELAY_STEPS,
    OBS_DIM,
    QCMD_SLICE,
    SENSED_SLICE,
)
from sim.objects import DEFAULT_OBJECT_MODEL, check_stiffness, resolve_scale
from sim.profiles import TABLE1, CommandProfile
from sim.scene import Pose, Scene, build_scene, episode_model

SOLVER = mujoco.mjtSolver.mjSOL_CG
"""Constraint solver. CG reproduces Newton's joint trajectories to within 5e-6 rad (the
smallest sensor noise studied is 1.4e-2 rad) at about twice the speed on this scene."""

NOISE_KINDS = ("none", "iid", "offset")
_COMPILE_LOCK = threading.Lock()


@dataclass(frozen=True)
class Noise:
    """Sensor noise on q and q_dot (never on q_cmd).

    ``iid``: independent N(0, var) per step and DoF (paper Sec. 3.3, eqs. 14-17).
    ``offset``: one constant N(0, var) offset per episode and DoF.
    """

    kind: str = "none"
    var: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in NOISE_KINDS:
            raise ValueError(f"noise kind {self.kind!r} unknown; expected one of {NOISE_KINDS}")
        if not (math.isfinite(self.var) and self.var >= 0.0):
            raise ValueError(f"noise variance {self.var!r} must be finite and >= 0")
        if (self.kind == "none") != (self.var == 0.0):
            raise ValueError(f"noise kind {self.kind!r} does not fit variance {self.var}")


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines one episode. ``seed`` drives the sensor noise.

    ``scale`` is the object's linear size factor; a size name (``"big"``) is accepted and
    stored as its scale (1.08).
    """

    shape: str
    scale: float
    stiffness: float
    pose: Pose
    seed: int
    noise: Noise = Noise()

    def __post_init__(self) -> None:
        check_stiffness(self.stiffness)
        object.__setattr__(self, "scale", resolve_scale(self.scale))


class UnstableEpisodeError(RuntimeError):
    """Raised when episodes triggered MuJoCo warnings or produced non-finite values."""


@dataclass(frozen=True)
class EpisodeResult:
    """One simulated episode: its observations, or why there are none."""

    spec: EpisodeSpec
    obs: np.ndarray | None  # (steps, 33) float32, None when unstable
    warnings: dict[str, int]  # MuJoCo warning name -> count (only non-zero)
    finite: bool

    @property
    def stable(self) -> bool:
        """No MuJoCo warning and only finite values."""
        return self.finite and not self.warnings


def initial_state(scene: Scene, model: mujoco.MjModel) -> np.ndarray:
    """Full physics state at t = 0: hand at rest in its held posture, object undeformed."""
    data = mujoco.MjData(model)
    for name, value in HELD_JOINTS.items():
        data.joint(name).qpos[0] = value
    mujoco.mj_forward(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def observations(sensed: np.ndarray, q_cmd: np.ndarray) -> np.ndarray:
    """Assemble y[t] = [q[t-1], q_dot[t-1], q_cmd[t]] (1 ms sensor delay, Sec. 2.4).

    ``sensed`` row t holds (q, q_dot) at the start of step t, as rollout's sensor rows do;
    before the first sample the sensor repeats the initial state.
    """
    steps = sensed.shape[0]
    obs = np.empty((steps, OBS_DIM), dtype=np.float64)
    d = OBS_DELAY_STEPS
    obs[d:, SENSED_SLICE] = sensed[: steps - d]
    obs[:d, SENSED_SLICE] = sensed[0]
    obs[:, QCMD_SLICE] = q_cmd
    return obs


def add_noise(obs: np.ndarray, noise: Noise, rng: np.random.Generator) -> np.ndarray:
    """Return obs with sensor noise added to the q and q_dot channels only."""
    out = obs.copy()
    if noise.kind == "none":
        return out
    std = math.sqrt(noise.var)
    shape = out[:, SENSED_SLICE].shape if noise.kind == "iid" else (1, 2 * N_DOF)
    out[:, SENSED_SLICE] += rng.normal(0.0, std, size=shape)
    return out


def noisy_observation(clean: np.ndarray, spec: EpisodeSpec) -> np.ndarray:
    """The stored float32 observation of ``spec`` from its float32 noise-free observation.

    Noise is added to the float32 clean values, so a noise split derived from a stored clean
    split gives the same bytes as one simulated from scratch.
    """
    if spec.noise.kind == "none":
        return clean
    return add_noise(clean.astype(np.float64), spec.noise, noise_rng(spec.seed)).astype(np.float32)


def noise_rng(seed: int) -> np.random.Generator:
    """The sensor-noise stream of an episode (independent of its pose stream)."""
    return np.random.default_rng([seed, 1])


def _warning_counts(data: mujoco.MjData) -> dict[str, int]:
    counts = {}
    for i, w in enumerate(data.warning):
        if w.number:
            counts[mujoco.mjtWarning(i).name] = int(w.number)
    return counts


def run_episodes(
    specs: Sequence[EpisodeSpec],
    profile: CommandProfile = TABLE1,
    object_model: str = DEFAULT_OBJECT_MODEL,
    workers: int | None = None,
    on_done: Callable[[EpisodeResult], None] | None = None,
) -> Iterator[EpisodeResult]:
    """Simulate episodes in parallel; yield results in the order of ``specs``."""
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")
    q_cmd = profile.commands()

    def one(spec: EpisodeSpec) -> EpisodeResult:
        with _COMPILE_LOCK:  # MjSpec compilation is not thread-safe; a cached scene is returned at once
            scene = build_scene(spec.shape, spec.scale, object_model)
        model = episode_model(scene, spec.stiffness, spec.pose)
        model.opt.solver = SOLVER
        data = mujoco.MjData(model)
        _, sensed = mujoco.rollout.rollout(
            model,
            data,
            initial_state(scene, model)[None],
            scene.control(q_cmd)[None],
            nstep=profile.steps,
        )
        sensed = sensed[0]
        warnings = _warning_counts(data)
        finite = bool(np.isfinite(sensed).all())
        obs = None
        if finite and not warnings:
            obs = noisy_observation(observations(sensed, q_cmd).astype(np.float32), spec)
        return EpisodeResult(spec=spec, obs=obs, warnings=warnings, finite=finite)

    with ThreadPoolExecutor(max_workers=workers) as pool:
        for result in pool.map(one, specs):
            if on_done is not None:
                on_done(result)
            yield result


def run_episode(
    spec: EpisodeSpec, profile: CommandProfile = TABLE1, object_model: str = DEFAULT_OBJECT_MODEL
) -> EpisodeResult:
    """Simulate one episode in this thread."""
    return next(run_episodes([spec], profile, object_model, workers=1))


__all__ = [
    "EpisodeResult",
    "EpisodeSpec",
    "Noise",
    "UnstableEpisodeError",
    "add_noise",
    "initial_state",
    "noise_rng",
    "observations",
    "run_episode",
    "run_episodes",
]

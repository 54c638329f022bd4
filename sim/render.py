"""Pictures of the scene: offscreen snapshots (paper Fig. 3) and trajectories (Fig. 4).

Set ``MUJOCO_GL`` (``egl`` or ``osmesa``) before MuJoCo is first imported; the
``grasp-belief`` CLI defaults it to ``egl``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402

from sim.constants import FLEXION_JOINTS, Q_SLICE, QCMD_SLICE, QDOT_SLICE, SHAPES, TIMESTEP  # noqa: E402
from sim.episode import SOLVER, EpisodeSpec, initial_state, run_episodes  # noqa: E402
from sim.profiles import TABLE1, CommandProfile  # noqa: E402
from sim.scene import OBJECT_PLACEMENT, Pose, build_scene, episode_model  # noqa: E402

SNAPSHOT_TIME = 1.6  # s, late in the closing phase: every finger is on the object


def grasp_state(
    shape: str, k: float, t: float = SNAPSHOT_TIME, size: str = "normal", profile: CommandProfile = TABLE1
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Model and data of one noise-free grasp at time ``t`` (s)."""
    scene = build_scene(shape, size)
    model = episode_model(scene, k, Pose())
    model.opt.solver = SOLVER
    data = mujoco.MjData(model)
    steps = max(1, round(t / TIMESTEP))
    state, _ = mujoco.rollout.rollout(
        model, data, initial_state(scene, model)[None], scene.control(profile.commands()[:steps])[None], nstep=steps
    )
    mujoco.mj_setState(model, data, state[0, -1], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, data)
    return model, data


def render_snapshot(
    shape: str, k: float = 50.0, t: float = SNAPSHOT_TIME, width: int = 480, height: int = 400
) -> np.ndarray:
    """An RGB image (H, W, 3) of the hand grasping ``shape`` at time ``t``."""
    model, data = grasp_state(shape, k, t)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = np.array(OBJECT_PLACEMENT[shape][0]) + np.array([-0.03, -0.02, 0.0])
    cam.distance, cam.azimuth, cam.elevation = 0.45, 60.0, -35.0
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera=cam)
        return renderer.render().copy()


def write_snapshots(out_dir: Path, k: float = 50.0) -> list[Path]:
    """One PNG per shape plus a side-by-side panel (as the paper's Figure 3)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    images = {s: render_snapshot(s, k) for s in SHAPES}
    paths = []
    for shape, img in images.items():
        path = out_dir / f"snapshot_{shape}.png"
        plt.imsave(path, img)
        paths.append(path)
    fig, axes = plt.subplots(1, len(SHAPES), figsize=(4 * len(SHAPES), 3.6))
    for ax, (shape, img) in zip(axes, images.items(), strict=True):
        ax.imshow(img)
        ax.set_title(f"{shape}, k = {k:g} N/m, t = {SNAPSHOT_TIME:g} s")
        ax.axis("off")
    fig.tight_layout()
    path = out_dir / "snapshots.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path, *paths]


def plot_trajectories(
    out_path: Path, stiffness: tuple[float, float] = (1.0, 197.0), workers: int | None = None
) -> Path:
    """Plot joint angles, commands and velocities of the softest and stiffest objects.

    One curve per shape and k (as the paper's Figure 4), noise-free, at the nominal pose.
    """
    specs = [EpisodeSpec(s, "normal", k, Pose(), seed=0) for s in SHAPES for k in stiffness]
    results = list(run_episodes(specs, workers=workers))
    t = np.arange(results[0].obs.shape[0]) * TIMESTEP
    fig, axes = plt.subplots(2, len(FLEXION_JOINTS), figsize=(2.0 * len(FLEXION_JOINTS), 5.0), sharex=True)
    colours = {"cylinder": "tab:orange", "box": "tab:blue", "sphere": "tab:green"}
    for r in results:
        style = "-" if r.spec.stiffness == stiffness[0] else "--"
        label = f"{r.spec.shape}, k={r.spec.stiffness:g}"
        for j in range(len(FLEXION_JOINTS)):
            axes[0, j].plot(t, r.obs[:, Q_SLICE][:, j], style, color=colours[r.spec.shape], lw=1, label=label)
            axes[1, j].plot(t, r.obs[:, QDOT_SLICE][:, j], style, color=colours[r.spec.shape], lw=1)
    for j, name in enumerate(FLEXION_JOINTS):
        axes[0, j].plot(t, results[0].obs[:, QCMD_SLICE][:, j], ":", color="k", lw=1, label="command")
        axes[0, j].set_title(name, fontsize=9)
        axes[1, j].set_xlabel("t (s)", fontsize=8)
    axes[0, 0].set_ylabel("q (rad)")
    axes[1, 0].set_ylabel("q_dot (rad/s)")
    axes[0, -1].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=90)
    plt.close(fig)
    return out_path

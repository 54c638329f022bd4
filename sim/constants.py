"""Names and numbers shared by the whole simulator, defined once.

Joint, actuator and observation-channel names follow the MuJoCo Menagerie
``wonik_allegro`` model (ff = index, mf = middle, rf = ring, th = thumb). Everything
else addresses the scene by these names; indices are resolved from names after
compilation (see :mod:`sim.scene`).
"""

from __future__ import annotations

SHAPES: tuple[str, ...] = ("cylinder", "box", "sphere")
"""The one shape order of the project (labels are indices into this tuple)."""

SIZES: tuple[str, ...] = ("small", "normal", "big")
SIZE_SCALE: dict[str, float] = {"small": 0.92, "normal": 1.0, "big": 1.08}
"""Named sizes of the paper's splits as linear scales of spacing and capsule size. The
authors' scripts had no working "small" objects (identical to normal) and scaled "big" by
26/24 = 1.083 (box, cylinder) and 28/26 = 1.077 (sphere); this project uses one symmetric
factor for every shape. Any other size is a float scale in :data:`SCALE_RANGE`."""

SCALE_RANGE: tuple[float, float] = (0.75, 1.25)
"""Object scales the scene is checked to simulate: every shape at both ends, k = 1 and 197
N/m, nominal and jittered poses, runs with no MuJoCo warning (tests/sim/test_physics.py).
Above about 1.07 (box) and 1.09 (sphere) the object touches the proximal or thumb links at
rest at some poses (the paper's big box does, by up to 2 mm); the soft shell takes it."""

FINGERS: tuple[str, ...] = ("ff", "mf", "rf", "th")

ALL_JOINTS: tuple[str, ...] = tuple(f"{f}j{i}" for f in FINGERS for i in range(4))
"""The 16 hand joints, in kinematic-tree order."""

FLEXION_JOINTS: tuple[str, ...] = (
    "ffj1",
    "ffj2",
    "ffj3",
    "mfj1",
    "mfj2",
    "mfj3",
    "rfj1",
    "rfj2",
    "rfj3",
    "thj2",
    "thj3",
)
"""The 11 commanded flexion joints (paper Sec. 2.4: 11 DoF), in observation order."""

HELD_JOINTS: dict[str, float] = {
    "ffj0": 0.0,
    "mfj0": 0.0,
    "rfj0": 0.0,
    # The paper holds these at 0; thj0's range starts at 0.263 rad and MuJoCo 4 enforces
    # ranges, so it is held at its lower limit, the posture nearest the paper's.
    "thj0": 0.263,
    "thj1": 0.0,
}
"""The five joints held at a fixed posture (rad) while the flexion joints move."""

N_DOF = len(FLEXION_JOINTS)
OBS_DIM = 3 * N_DOF
CHANNELS: tuple[str, ...] = (
    tuple(f"q_{j}" for j in FLEXION_JOINTS)
    + tuple(f"qdot_{j}" for j in FLEXION_JOINTS)
    + tuple(f"qcmd_{j}" for j in FLEXION_JOINTS)
)
"""Names of the 33 observation channels: y = [q, q_dot, q_cmd] (paper Sec. 2.1)."""

Q_SLICE = slice(0, N_DOF)
QDOT_SLICE = slice(N_DOF, 2 * N_DOF)
QCMD_SLICE = slice(2 * N_DOF, 3 * N_DOF)
SENSED_SLICE = slice(0, 2 * N_DOF)
"""Channels that carry sensor noise (q and q_dot; the command is known exactly)."""

TIMESTEP = 0.001
"""Simulation step (s), paper Sec. 2.4 / authors' scripts."""
EPISODE_STEPS = 2200
"""2.2 s episodes (Table 1)."""
OBS_DELAY_STEPS = 1
"""Sensor delay of 1 ms (Sec. 2.4): y[t] holds the joint state of step t - 1."""

ACTUATOR_KP = 1.0
JOINT_DAMPING = 0.1
HAND_DENSITY = 800.0
FLEXION_CMD_RANGE = (0.0, 2.0)
"""The authors clip flexion commands to [0, 2] rad."""

STIFFNESS_RANGE = (1.0, 197.0)
"""Training stiffness range (N/m), Sec. 2.4."""

POSE_JITTER_POS = 0.005
"""Object position jitter, uniform +-5 mm per axis (Sec. 2.4)."""
POSE_JITTER_ANGLE_DEG = 5.0
"""Object orientation jitter: random axis, angle uniform in [0, 5] deg (Sec. 2.4)."""

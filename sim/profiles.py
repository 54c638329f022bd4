"""Probe command profiles as data: phases with per-joint levels.

A :class:`CommandProfile` is a list of :class:`Phase` entries. Each phase holds for
``[start, end)`` seconds and produces, for every commanded joint ``j``,

    q_cmd_j(tau) = offset_j + amplitude_j * sin(omega * (tau - phase_shift))    (sin phase)
    q_cmd_j(tau) = level_j                                                       (hold phase)

so a new probe is declared the same way as the paper's Table 1, without code.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import numpy as np

from sim.constants import EPISODE_STEPS, FLEXION_CMD_RANGE, FLEXION_JOINTS, TIMESTEP


@dataclass(frozen=True)
class Phase:
    """One phase of a command profile.

    Attributes:
        start: Phase start time (s), inclusive.
        end: Phase end time (s), exclusive.
        kind: ``"hold"`` (constant ``levels``) or ``"sin"``
            (``levels_j * sin(omega * (tau - shift))``).
        levels: Per-joint level (hold) or amplitude (sin), rad, keyed by joint name;
            joints not named get 0.
        omega: Angular frequency of a sin phase (rad/s).
        shift: Time shift of a sin phase (s).
    """

    start: float
    end: float
    kind: str = "hold"
    levels: dict[str, float] = field(default_factory=dict)
    omega: float = 1.0
    shift: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("hold", "sin"):
            raise ValueError(f"phase kind {self.kind!r} unknown; expected 'hold' or 'sin'")
        if not self.end > self.start:
            raise ValueError(f"phase end {self.end} must exceed start {self.start}")
        unknown = set(self.levels) - set(FLEXION_JOINTS)
        if unknown:
            raise ValueError(f"unknown joints {sorted(unknown)} in phase; expected any of {FLEXION_JOINTS}")


@dataclass(frozen=True)
class CommandProfile:
    """A sequence of phases covering one episode of ``steps`` control steps.

    ``sense`` is the interval (s) in which the fingers press the object: what a
    non-neural reference reads (``percept.reference.features``); None means the whole
    episode. ``summary`` says in one line what the probe is for.
    """

    name: str
    phases: tuple[Phase, ...]
    steps: int = EPISODE_STEPS
    dt: float = TIMESTEP
    sense: tuple[float, float] | None = None
    summary: str = ""

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"profile name {self.name!r} must be a non-empty word (letters, digits, _)")
        if self.steps < 1 or not self.dt > 0:
            raise ValueError(f"profile {self.name!r}: steps={self.steps} and dt={self.dt} must be positive")
        if not self.phases:
            raise ValueError(f"profile {self.name!r} has no phases")
        if self.sense is not None:
            a, b = self.sense
            if not 0.0 <= a < b <= self.duration + 1e-9:
                raise ValueError(
                    f"profile {self.name!r}: sense window {self.sense} s must satisfy"
                    f" 0 <= start < end <= {self.duration} s"
                )

    def fingerprint(self) -> str:
        """SHA-256 of what the hand is commanded (the commands, dt) and what is read (``sense``).

        Data sets of a profile other than Table 1's store it, so that a profile whose
        definition changed under the same name is not mistaken for the old one.
        """
        h = hashlib.sha256(np.ascontiguousarray(self.commands(), dtype="<f8").tobytes())
        h.update(json.dumps({"dt": self.dt, "steps": self.steps, "sense": self.sense_window}).encode())
        return h.hexdigest()

    @property
    def duration(self) -> float:
        """Length of one probe (s): what a probe with this profile costs the robot in time."""
        return self.steps * self.dt

    @property
    def sense_window(self) -> tuple[float, float]:
        """The pressing interval (s), the whole episode when ``sense`` is None."""
        return self.sense if self.sense is not None else (0.0, self.duration)

    def commands(self) -> np.ndarray:
        """Return the (steps, 11) flexion commands, clipped to the authors' [0, 2] rad."""
        tau = np.arange(self.steps) * self.dt
        out = np.zeros((self.steps, len(FLEXION_JOINTS)))
        # Round the time grid so that phase boundaries (0.2 s = step 200) are exact.
        tau_r = np.round(tau, 9)
        for phase in self.phases:
            mask = (tau_r >= phase.start) & (tau_r < phase.end)
            levels = np.array([phase.levels.get(j, 0.0) for j in FLEXION_JOINTS])
            if phase.kind == "hold":
                out[mask] = levels
            else:
                wave = np.sin(phase.omega * (tau[mask] - phase.shift))
                out[mask] = wave[:, None] * levels[None, :]
        return np.clip(out, *FLEXION_CMD_RANGE)


def _per_finger(mcp: float, pip: float, dip: float, th2: float, th3: float) -> dict[str, float]:
    levels = {}
    for f in ("ff", "mf", "rf"):
        levels[f"{f}j1"], levels[f"{f}j2"], levels[f"{f}j3"] = mcp, pip, dip
    levels["thj2"], levels["thj3"] = th2, th3
    return levels


# Table 1, read as the authors' scripts implement it (paper_setup.md): the paper's text
# assigns the three thumb values to three thumb joints, the scripts (which produced the
# data) use them for the MCP/PIP/DIP of every finger and thumb joints 2/3. We follow the
# scripts. Pre-touch level B_j, closing amplitude A_j (rad).
_PRETOUCH = _per_finger(mcp=0.175, pip=0.125, dip=0.0625, th2=0.175, th3=0.05)
_CLOSING = _per_finger(mcp=0.84, pip=0.60, dip=0.30, th2=0.84, th3=0.24)

TABLE1 = CommandProfile(
    name="table1",
    phases=(
        Phase(0.0, 0.2, "hold", {}),
        Phase(0.2, 0.4, "hold", _PRETOUCH),
        # Slow closing: A_j sin(tau - 0.2) for tau in [0.4, 1.8): sin runs 0.20 .. 0.99.
        Phase(0.4, 1.8, "sin", _CLOSING, omega=1.0, shift=0.2),
        # Release: the scripts command a tiny opening, clipped to 0 here.
        Phase(1.8, 2.2, "hold", {}),
    ),
    sense=(0.4, 1.8),
    summary="the paper's probe (Table 1): pre-touch, slow sinusoidal closing, release",
)


def _scaled(levels: dict[str, float], factor: float) -> dict[str, float]:
    return {j: factor * v for j, v in levels.items()}


# Two-level press (docs/profiles.md). Where a finger meets the object depends on the pose
# jitter, which scatters the joint angles more than the whole k range moves them (port notes).
# At a steady press the PD torque Kp (q_cmd - q) balances the object's spring, so the change of
# q between two held levels, against the change commanded, is set by k and not by where the
# contact began: stepping the command and holding each level reads that difference.
STAIR_LOW, STAIR_HIGH = 0.7, 1.2  # x Table 1's closing amplitude A_j
PRESS_START = 0.4  # s: the first press, after 0.2 s of rest and 0.2 s of pre-touch (where Table 1 closes)


def _two_presses(
    name: str, step: float, end: float, summary: str, levels: tuple[float, float] = (STAIR_LOW, STAIR_HIGH)
) -> CommandProfile:
    """Rest, Table 1's pre-touch, ``levels[0]`` x A_j from PRESS_START, ``levels[1]`` x A_j from ``step`` to ``end``."""
    first, second = levels
    return CommandProfile(
        name=name,
        phases=(
            Phase(0.0, 0.2, "hold", {}),
            Phase(0.2, PRESS_START, "hold", _PRETOUCH),
            Phase(PRESS_START, step, "hold", _scaled(_CLOSING, first)),
            Phase(step, end, "hold", _scaled(_CLOSING, second)),
        ),
        steps=round(end / TIMESTEP),
        sense=(PRESS_START, end),
        summary=summary,
    )


STAIR = _two_presses(
    "stair",
    1.3,
    2.2,
    "two held presses (0.7 A, then 1.2 A of Table 1's amplitude): their difference reads k, not the contact",
)

# Deep press and hold (docs/profiles.md). Against a stiff object the finger stops near the
# surface and the PD torque Kp (q_cmd - q) is what presses it in, so the penetration that
# carries k grows with how far past the surface the command goes; holding removes the object
# damping's share of the force. The command rises as fast as the hand follows (a quarter sine
# from the pre-touch level to SQUEEZE_LEVEL x A_j by SQUEEZE_TOP), then holds.
SQUEEZE_LEVEL, SQUEEZE_OMEGA, SQUEEZE_TOP = 1.4, 2.5, 0.95  # x A_j, rad/s, s
_SQUEEZE_SHIFT = 0.4 - math.asin(math.sin(0.2) / SQUEEZE_LEVEL) / SQUEEZE_OMEGA  # starts where Table 1 closes from
SQUEEZE = CommandProfile(
    name="squeeze",
    phases=(
        Phase(0.0, 0.2, "hold", {}),
        Phase(0.2, 0.4, "hold", _PRETOUCH),
        Phase(0.4, SQUEEZE_TOP, "sin", _scaled(_CLOSING, SQUEEZE_LEVEL), omega=SQUEEZE_OMEGA, shift=_SQUEEZE_SHIFT),
        Phase(SQUEEZE_TOP, 2.2, "hold", _scaled(_CLOSING, SQUEEZE_LEVEL)),
    ),
    sense=(0.4, 2.2),
    summary="a deep press (1.4 A of Table 1's amplitude) reached by 0.95 s and held: more penetration at the stiff end",
)

# Short press (docs/profiles.md): stair's first level alone, and the episode ends when it
# would step up. A probe's cost is its time, and most objects are gripped after one grasp:
# where a shallow, short press reads k well enough (the stiff half, whose success window is as
# wide in N/m as its k is large), a planner that chooses its probe pays 0.59 of a Table 1
# probe, and keeps the two-level press for the objects that need it.
PRESS_END = 1.3  # s: stair's step up
PRESS = CommandProfile(
    name="press",
    phases=STAIR.phases[:3],
    steps=round(PRESS_END / TIMESTEP),
    sense=(0.4, PRESS_END),
    summary="one held press at 0.7 A (stair's first level), 1.3 s in all: 0.59 of Table 1's time",
)

# Quick stair (docs/profiles.md): stair's two levels held for 0.45 s each, in a 1.3 s episode.
# The difference of the two presses is what reads k (stair, above); the screen found the hand
# close enough to steady after 0.45 s for it to read k as well as the 0.9 s holds do above
# 5 N/m, at 0.59 of the time.
QUICKSTAIR_STEP = 0.85  # s: the step up, halfway through the pressing interval
QUICKSTAIR = _two_presses(
    "quickstair",
    QUICKSTAIR_STEP,
    PRESS_END,
    "stair's two presses held 0.45 s each, 1.3 s in all: 0.59 of Table 1's time",
)

# Tap (docs/profiles.md): stair's two levels held 0.2 s each, 0.8 s in all. The grip window is
# a ratio (decide.outcome), so a grasp only needs k to within the window's factor, and the
# stiff half reads well after a short settling: the screen found 0.2 s holds reading k above
# 30 N/m better than Table 1 at 0.36 of its time, and the soft end worse. It is the cheap
# first touch of a planner that keeps the longer presses for the objects it finds soft.
TAP_STEP, TAP_END = 0.6, 0.8  # s: the step up and the end; each level is held 0.2 s
TAP = _two_presses(
    "tap",
    TAP_STEP,
    TAP_END,
    "stair's two presses held 0.2 s each, 0.8 s in all: 0.36 of Table 1's time, for the stiff half",
)

# Ease-off (docs/profiles.md): quickstair's two levels in the other order, pressed in to the
# high level and eased back to the low one, 1.3 s in all. Both levels are held near a steady
# state either way; eased back, the finger is already in contact and the object's spring pushes
# it out instead of the command carrying it in. The 30-pose screen (docs/experiments/
# 2026-12-22-active-soft-classes.md, non-neural reference) found it reading k <= 5 N/m 18 %
# closer than quickstair; the standard screen (docs/profiles.md) does not, and its calibrated
# estimator reads the soft end closer and 5-20 N/m less well (2026-12-25-ease-off-probe.md).
EASEOFF = _two_presses(
    "easeoff",
    QUICKSTAIR_STEP,
    PRESS_END,
    "quickstair's presses in the other order (1.2 A, eased to 0.7 A), 1.3 s in all: for the soft end",
    levels=(STAIR_HIGH, STAIR_LOW),
)

PROFILES: dict[str, CommandProfile] = {p.name: p for p in (TABLE1, STAIR, SQUEEZE, PRESS, QUICKSTAIR, TAP, EASEOFF)}


def get_profile(name: str) -> CommandProfile:
    """Look up a registered profile by name."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; expected one of {sorted(PROFILES)}") from None


__all__ = [
    "CommandProfile",
    "EASEOFF",
    "Phase",
    "PRESS",
    "PROFILES",
    "QUICKSTAIR",
    "SQUEEZE",
    "STAIR",
    "TABLE1",
    "TAP",
    "get_profile",
]

"""Probe command profiles as data: phases with per-joint levels.

A :class:`CommandProfile` is a list of :class:`Phase` entries. Each phase holds for
``[start, end)`` seconds and produces, for every commanded joint ``j``,

    q_cmd_j(tau) = offset_j + amplitude_j * sin(omega * (tau - phase_shift))    (sin phase)
    q_cmd_j(tau) = level_j                                                       (hold phase)

so a new probe is declared the same way as the paper's Table 1, without code.
"""

from __future__ import annotations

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
    """A sequence of phases covering one episode of ``steps`` control steps."""

    name: str
    phases: tuple[Phase, ...]
    steps: int = EPISODE_STEPS
    dt: float = TIMESTEP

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
)

PROFILES: dict[str, CommandProfile] = {TABLE1.name: TABLE1}


def get_profile(name: str) -> CommandProfile:
    """Look up a registered profile by name."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; expected one of {sorted(PROFILES)}") from None


__all__ = ["CommandProfile", "Phase", "TABLE1", "PROFILES", "get_profile"]

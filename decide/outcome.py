"""The one grip-outcome model and the one cost config of the project.

The hand commands a squeeze depth ``d`` (m) beyond first contact; the contact force is
``k d`` (Hooke's law, paper eq. 18). The grasp holds if ``k d >= F_hold(shape)`` and crushes
the object if ``k d > W F_hold(shape)``. Equivalently, a depth ``d`` succeeds exactly when the
true stiffness lies in the window ``[F_hold / d, W F_hold / d]``: a depth chosen from a
stiffness estimate succeeds while the estimate's relative error stays within ``sqrt(W)``
(a factor 1.5 for the default W = 2.25). Every reward, metric and planner uses this module.

Instead of gripping, a planner may abstain: hand the object over (to a person, or to another
sensor). An abstention is neither a success nor a failure; it costs ``c_abstain``, more than
a probe and at most a failure, so it pays exactly when the grip would fail with probability
above ``c_abstain / c_fail``.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass

from decide.beliefs import SHAPES, shape_index

F_HOLD_N: tuple[float, ...] = (0.030, 0.040, 0.025)
"""Holding force (N) of cylinder / box / sphere, in :data:`SHAPES` order (the grip model of docs/decisions.md)."""

DEFAULT_WINDOW = 2.25
"""Crush force over holding force, W (the grip model of docs/decisions.md)."""

WINDOW_SWEEP: tuple[float, ...] = (1.5, 2.25, 4.0)
"""The windows every report sweeps."""

C_PROBE = 0.05
"""Cost of one probe (grasp), in units of one successful grip (the costs of docs/decisions.md)."""

C_FAIL = 1.0
"""Cost of a failed grip, a crush or a drop (the costs of docs/decisions.md)."""

C_ABSTAIN = 0.3
"""Cost of handing an object over instead of gripping it (the costs of docs/decisions.md): between a probe's and a
failure's, so abstaining beats gripping when the grip fails with probability above 0.3."""

ABSTAIN_COST_SWEEP: tuple[float, ...] = (0.1, 0.3, 0.5)
"""The abstention costs every report sweeps."""


class Outcome(enum.StrEnum):
    """What happened to the object: a grip's outcome, or an abstention (no grip)."""

    SUCCESS = "success"
    CRUSH = "crush"
    DROP = "drop"
    ABSTAIN = "abstain"

    @property
    def failed(self) -> bool:
        """A crush or a drop (an abstention is not a failure)."""
        return self is Outcome.CRUSH or self is Outcome.DROP


@dataclass(frozen=True)
class GripConfig:
    """Parameters of the grip-outcome model.

    Attributes:
        f_hold_n: Holding force (N) per shape, in :data:`SHAPES` order, each finite and > 0.
        window: Crush-to-hold force ratio W, finite and > 1.
    """

    f_hold_n: tuple[float, ...] = F_HOLD_N
    window: float = DEFAULT_WINDOW

    def __post_init__(self) -> None:
        forces = tuple(float(f) for f in self.f_hold_n)
        if len(forces) != len(SHAPES):
            raise ValueError(f"f_hold_n must have one force per shape in {SHAPES}, got {self.f_hold_n!r}")
        for name, f in zip(SHAPES, forces, strict=True):
            if not (math.isfinite(f) and f > 0.0):
                raise ValueError(f"f_hold_n[{name!r}] must be a finite force > 0 (N), got {f!r}")
        window = float(self.window)
        if not (math.isfinite(window) and window > 1.0):
            raise ValueError(f"window must be a finite ratio > 1, got {self.window!r}")
        object.__setattr__(self, "f_hold_n", forces)
        object.__setattr__(self, "window", window)

    def f_hold(self, shape: str) -> float:
        """Holding force (N) of a shape, by name."""
        return self.f_hold_n[shape_index(shape)]

    def stiffness_window(self, shape: str, depth_m: float) -> tuple[float, float]:
        """Stiffnesses (N/m) for which a grip at ``depth_m`` succeeds: ``[F_hold / d, W F_hold / d]``."""
        depth = _check_depth(depth_m)
        if depth == 0.0:
            raise ValueError("depth must be > 0 (m) for a finite stiffness window, got 0")
        low = self.f_hold(shape) / depth
        return (low, self.window * low)

    def centre_depth(self, stiffness: float, shape: str) -> float:
        """Depth (m) that puts ``stiffness`` at the log-space middle of its success window.

        That is ``d = sqrt(W) F_hold / k``: the window ``[F/d, W F/d]`` then spans the factor
        ``sqrt(W)`` on either side of ``k``.
        """
        k = _check_stiffness(stiffness)
        return math.sqrt(self.window) * self.f_hold(shape) / k


PROBE_DURATION_S = 2.2
"""Length of one Table 1 probe (s; the paper's 2.2 s episode, ``sim.profiles.TABLE1.duration``): the
probe whose cost ``CostConfig.c_probe`` is."""


@dataclass(frozen=True)
class CostConfig:
    """Costs shared by the environment's reward, the metrics and the expected-cost planner.

    Attributes:
        c_probe: Cost of every probe made on an object, the first one included (>= 0).
        c_fail: Cost of a crush or a drop (>= 0).
        c_abstain: Cost of handing the object over instead of gripping, in (0, c_fail]: free
            abstention would make every grip a needless risk, and one dearer than a failure
            would never be chosen.
    """

    c_probe: float = C_PROBE
    c_fail: float = C_FAIL
    c_abstain: float = C_ABSTAIN

    def __post_init__(self) -> None:
        for name in ("c_probe", "c_fail", "c_abstain"):
            raw = getattr(self, name)
            try:
                if isinstance(raw, bool | str | bytes):
                    raise TypeError
                value = float(raw)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a real number (a cost), got {raw!r}") from None
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite cost >= 0, got {raw!r}")
            object.__setattr__(self, name, value)
        if not 0.0 < self.c_abstain <= self.c_fail:
            raise ValueError(f"c_abstain must be a cost in (0, c_fail] = (0, {self.c_fail:g}], got {self.c_abstain!r}")

    def probe_cost(self, duration_s: float) -> float:
        """Cost of one probe lasting ``duration_s`` seconds: ``c_probe`` per Table 1 probe's length.

        A probe's cost is the robot's time, so a probe profile (``sim.profiles``) costs in
        proportion to its duration; Table 1's 2.2 s probe costs ``c_probe``.
        """
        if isinstance(duration_s, bool) or not isinstance(duration_s, numbers.Real) or not math.isfinite(duration_s):
            raise ValueError(f"a probe's duration must be a finite number of seconds, got {duration_s!r}")
        if duration_s <= 0.0:
            raise ValueError(f"a probe's duration must be > 0 s, got {duration_s!r}")
        return self.c_probe * float(duration_s) / PROBE_DURATION_S


def contact_force(stiffness: float, depth_m: float) -> float:
    """Contact force (N) of a squeeze ``depth_m`` (m) into an object of ``stiffness`` (N/m): k d (eq. 18)."""
    return _check_stiffness(stiffness) * _check_depth(depth_m)


def grip_outcome(stiffness: float, shape: str, depth_m: float, config: GripConfig | None = None) -> Outcome:
    """Outcome of a grip at ``depth_m`` on an object of true ``stiffness`` and ``shape``.

    Args:
        stiffness: True stiffness (N/m), finite and > 0.
        shape: True shape, one of :data:`SHAPES`.
        depth_m: Squeeze depth beyond contact (m), finite and >= 0 (0 never holds).
        config: Outcome parameters (default :class:`GripConfig()`).

    Returns:
        ``CRUSH`` if ``k d > W F_hold``, else ``SUCCESS`` if ``k d >= F_hold``, else ``DROP``.
    """
    cfg = config if config is not None else _DEFAULT_GRIP
    f_hold = cfg.f_hold(shape)
    force = contact_force(stiffness, depth_m)
    if force > cfg.window * f_hold:
        return Outcome.CRUSH
    if force >= f_hold:
        return Outcome.SUCCESS
    return Outcome.DROP


def realised_cost(outcome: Outcome | str, probes_used: int, costs: CostConfig | None = None) -> float:
    """Cost of one object: ``c_probe`` per probe (every probe, the first included) plus its end's cost.

    Args:
        outcome: The grip's outcome, or :attr:`Outcome.ABSTAIN`.
        probes_used: Number of grasps made on the object before gripping or abstaining (>= 0).
        costs: Cost parameters (default :class:`CostConfig()`).

    Returns:
        ``c_probe * probes_used`` plus ``c_fail`` for a crush or a drop, ``c_abstain`` for an
        abstention, nothing for a success.
    """
    cfg = costs if costs is not None else _DEFAULT_COSTS
    result = Outcome(outcome)
    n = _check_probes(probes_used)
    if result is Outcome.SUCCESS:
        end = 0.0
    elif result is Outcome.ABSTAIN:
        end = cfg.c_abstain
    else:
        end = cfg.c_fail
    return cfg.c_probe * n + end


def realised_reward(outcome: Outcome | str, probes_used: int, costs: CostConfig | None = None) -> float:
    """Reward of one object: 1 for a success, minus :func:`realised_cost`.

    Args:
        outcome: The grip's outcome, or :attr:`Outcome.ABSTAIN` (no success: minus its cost).
        probes_used: Number of grasps made on the object before gripping or abstaining (>= 0).
        costs: Cost parameters (default :class:`CostConfig()`).

    Returns:
        ``[success] - realised_cost(outcome, probes_used, costs)``.
    """
    success = 1.0 if Outcome(outcome) is Outcome.SUCCESS else 0.0
    return success - realised_cost(outcome, probes_used, costs)


def _check_stiffness(stiffness: float) -> float:
    k = float(stiffness)
    if not (math.isfinite(k) and k > 0.0):
        raise ValueError(f"stiffness must be a finite number > 0 (N/m), got {stiffness!r}")
    return k


def _check_depth(depth_m: float) -> float:
    d = float(depth_m)
    if not (math.isfinite(d) and d >= 0.0):
        raise ValueError(f"depth must be a finite number >= 0 (m), got {depth_m!r}")
    return d


def _check_probes(probes_used: int) -> int:
    if isinstance(probes_used, bool) or int(probes_used) != probes_used or probes_used < 0:
        raise ValueError(f"probes_used must be an integer >= 0, got {probes_used!r}")
    return int(probes_used)


_DEFAULT_GRIP = GripConfig()
_DEFAULT_COSTS = CostConfig()

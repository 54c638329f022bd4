"""Gymnasium environments ``grasp_belief/Regrasp-v0``, ``-v1`` and ``ActiveRegrasp-v0``: one object per episode.

``Regrasp-v0`` (:class:`RegraspEnv`):

Observation (Box(6), float32): fused stiffness mean (N/m), its standard deviation (both
clipped to +-:data:`OBS_STIFFNESS_BOUND`), the three shape probabilities (in
:data:`decide.SHAPES` order), probes used so far.
Actions (Discrete(2)): 0 re-probe, 1 grip at the grip rule's depth.

An episode is one object: ``reset`` grasps it once; each re-probe grasps it again and fuses
(:func:`decide.fuse` with the source's prior and rho). Rewards: ``-c_probe`` for each
re-probe when it is made; on the grip, 1 for a success, ``-c_fail`` for a crush or a drop,
and ``-c_probe`` for the first grasp (made at reset, when no reward can be paid), so an
episode's return equals :func:`decide.outcome.realised_reward`. A re-probe asked for at
``max_probes`` grips instead (at the grip rule's depth). The episode terminates on the
grip. Ground truth is only in ``info``. ``reset(options={"object": i})`` picks object i;
otherwise one is drawn from ``self.np_random``.

``Regrasp-v1`` (:class:`RegraspAbstainEnv`) adds the hand-over. Observation (Box(7),
float32): v0's six values, then the fused shift score (:func:`decide.fuse`'s mean of the
grasps' scores, clipped to [0, :data:`OBS_SHIFT_BOUND`]; 0 where the beliefs carry none:
an absent score is taken as familiar). Actions (Discrete(3)): 0 re-probe, 1 grip at the grip rule's depth,
2 abstain (hand the object over). Rewards are minus the realised cost, as every planner
counts it: ``-c_probe`` for each re-probe, and on the end ``-c_probe`` for the first grasp
plus ``-c_fail`` for a crush or a drop, ``-c_abstain`` for an abstention, nothing more for a
success; an episode's return is ``-realised_cost`` (:func:`decide.outcome.realised_cost`).
Without v0's +1 for a success, a hand-over forgoes no reward, so the return ranks the three
ends exactly as the costs do. It terminates on the grip or the abstention.

``ActiveRegrasp-v0`` (:class:`ActiveRegraspEnv`) chooses how to touch: its source holds a
bank per probe profile (:class:`decide.ProfileBanks`), and ``reset`` grasps nothing.
Observation (Box(7 + P), float32, P profiles): the fused belief's stiffness mean, standard
deviation, three shape probabilities, grasps so far and shift score as in v1 (the sources'
prior before the first grasp), then the number of grasps made with each profile (in
``source.profiles`` order). Actions (Discrete(2 + P)): 0 grip at the grip rule's depth, 1
abstain, 2 + i probe with profile i (:func:`decide.fuse_profiles` fuses the grasps). A probe
asked for at ``max_probes`` grips instead. Rewards are minus the realised cost as
:func:`decide.run_active_object` counts it: each probe's cost (by its profile's duration) when
it is made, and the end's ``c_fail`` or ``c_abstain``; an episode's return is minus that
loop's cost. A grip or hand-over before any grasp is allowed (a blind end).

In all three, once an episode has terminated, ``step`` raises until ``reset`` starts the next.

The default source is the shipped probe bank :data:`DEFAULT_BANK` (real probes of the iid
split by the shipped standard model).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from decide.beliefs import Belief
from decide.closed_loop import episode_step
from decide.fusion import fuse
from decide.outcome import CostConfig, GripConfig, Outcome, realised_cost
from decide.planners import DEFAULT_MAX_PROBES, Abstain, Reprobe
from decide.profile_fusion import fuse_profiles
from decide.profile_sources import ProfileBanks
from decide.sources import BankSource, ProbeSource

ENV_ID = "grasp_belief/Regrasp-v0"
ENV_ID_V1 = "grasp_belief/Regrasp-v1"
ENV_ID_ACTIVE = "grasp_belief/ActiveRegrasp-v0"
BANKS_DIR = Path(__file__).resolve().parent / "banks"
"""The shipped probe banks, named ``SPLIT_MODEL.npz``."""
DEFAULT_MODEL_NAME = "world"
"""The shipped default estimator (``models/<name>``: the ensemble trained on ``world``); its banks are the defaults."""
DEFAULT_BANK = BANKS_DIR / f"iid_{DEFAULT_MODEL_NAME}.npz"
DEFAULT_VAL_BANK = BANKS_DIR / f"val_log_{DEFAULT_MODEL_NAME}.npz"
REPROBE, GRIP, ABSTAIN = 0, 1, 2
ACTIVE_GRIP, ACTIVE_ABSTAIN, ACTIVE_FIRST_PROBE = 0, 1, 2  # ActiveRegrasp-v0: 2 + i probes with profile i
OBS_STIFFNESS_BOUND = 1000.0  # N/m: observed mean and std are clipped to +-this (training k spans 1-197)
OBS_SHIFT_BOUND = 100.0  # observed shift score clipped to this (about 1 on the training data)


class RegraspEnv(gym.Env):
    """Decide, from the fused belief, whether to grasp an object again or to grip it."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        source: ProbeSource | None = None,
        *,
        grip: GripConfig | None = None,
        costs: CostConfig | None = None,
        max_probes: int = DEFAULT_MAX_PROBES,
    ) -> None:
        if source is None:
            if not DEFAULT_BANK.exists():
                raise FileNotFoundError(f"default probe bank {DEFAULT_BANK} is missing; pass source=BankSource(...)")
            source = BankSource(DEFAULT_BANK)
        self.source = source
        self.grip = grip or GripConfig()
        self.costs = costs or CostConfig()
        limit = max_probes if source.max_probes is None else min(max_probes, source.max_probes)
        if limit < 1:
            raise ValueError(f"max_probes={max_probes} must be >= 1")
        self.max_probes = limit
        bound = OBS_STIFFNESS_BOUND
        self.observation_space = spaces.Box(
            low=np.array([-bound, 0, 0, 0, 0, 1], dtype=np.float32),
            high=np.array([bound, bound, 1, 1, 1, limit], dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Discrete(2)
        self._obj = 0
        self._beliefs: list[Belief] = []
        self._fused: Belief | None = None
        self._done = False

    def _observe(self) -> np.ndarray:
        b = self._fused
        obs = np.array([b.stiffness_mean, b.std, *b.shape_probs, len(self._beliefs)], dtype=np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _probe(self) -> None:
        self._beliefs.append(self.source.probe(self._obj, len(self._beliefs)))
        self._fused = fuse(self._beliefs, self.source.prior, rho=self.source.rho)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new object (``options={"object": i}`` to choose it) and grasp it once."""
        super().reset(seed=seed)
        self._obj = _chosen_object(self, options)
        self._beliefs = []
        self._done = False
        self._probe()
        return self._observe(), self._info()

    def _info(self, **extra: Any) -> dict[str, Any]:
        truth = self.source.truth(self._obj)
        return {
            "object": self._obj,
            "stiffness": truth.stiffness,
            "shape": truth.shape,
            "probes_used": len(self._beliefs),
            **extra,
        }

    def _check_step(self, action: int, meaning: str) -> None:
        if self._fused is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has terminated (the object was gripped or handed over): call reset()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} must be {meaning}")

    def _step(self, action: int) -> tuple[float | None, Outcome] | None:
        """:func:`decide.closed_loop.episode_step` of an action: None after a re-probe, else the end.

        The grip action is a re-probe taken as at the limit: it grips at the grip rule's depth.
        """
        n = len(self._beliefs)
        decided = Abstain() if int(action) == ABSTAIN else Reprobe()
        limit = self.max_probes if int(action) == REPROBE else n
        end = episode_step(decided, self._fused, n, limit, self.source.truth(self._obj), self.grip, self)
        if end is None:
            self._probe()
        return end

    def step(self, action: int):
        """Re-probe (0) or grip (1); see the module docstring for rewards."""
        self._check_step(action, "0 (re-probe) or 1 (grip)")
        end = self._step(action)
        if end is None:
            return self._observe(), -self.costs.c_probe, False, False, self._info()
        depth, outcome = end
        reward = (1.0 if outcome is Outcome.SUCCESS else -self.costs.c_fail) - self.costs.c_probe
        self._done = True
        obs = self._observe()
        return obs, reward, True, False, self._info(outcome=outcome.value, depth_m=depth)


class RegraspAbstainEnv(RegraspEnv):
    """Decide, from the fused belief and its shift score, to grasp again, grip, or hand the object over.

    ``grasp_belief/Regrasp-v1``: the module docstring gives the observation, the actions and
    the rewards. The constructor is :class:`RegraspEnv`'s; ``costs.c_abstain`` prices the
    hand-over.
    """

    def __init__(
        self,
        source: ProbeSource | None = None,
        *,
        grip: GripConfig | None = None,
        costs: CostConfig | None = None,
        max_probes: int = DEFAULT_MAX_PROBES,
    ) -> None:
        super().__init__(source, grip=grip, costs=costs, max_probes=max_probes)
        low, high = self.observation_space.low, self.observation_space.high
        self.observation_space = spaces.Box(
            low=np.append(low, np.float32(0.0)), high=np.append(high, np.float32(OBS_SHIFT_BOUND)), dtype=np.float32
        )
        self.action_space = spaces.Discrete(3)

    def _observe(self) -> np.ndarray:
        b = self._fused
        shift = 0.0 if b.shift is None else b.shift
        obs = np.array([b.stiffness_mean, b.std, *b.shape_probs, len(self._beliefs), shift], dtype=np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def step(self, action: int):
        """Re-probe (0), grip (1) or abstain (2); the reward is minus the cost (module docstring)."""
        self._check_step(action, "0 (re-probe), 1 (grip) or 2 (abstain)")
        end = self._step(action)
        if end is None:
            return self._observe(), -self.costs.c_probe, False, False, self._info()
        self._done = True
        # The re-probes were paid as they were made; the first grasp (made at reset) is paid
        # now, with the end's cost: realised_cost of one probe.
        depth, outcome = end
        reward = -realised_cost(outcome, 1, self.costs)
        return self._observe(), reward, True, False, self._info(outcome=outcome.value, depth_m=depth)


class ActiveRegraspEnv(gym.Env):
    """Choose, before each grasp, which probe profile to grasp with, or grip, or hand the object over.

    ``grasp_belief/ActiveRegrasp-v0``: the module docstring gives the observation, the actions
    and the rewards.

    Args:
        source: One bank per profile of the same objects, with their error correlation.
        grip: Outcome parameters (default :class:`GripConfig()`).
        costs: Probe, failure and hand-over costs (default :class:`CostConfig()`).
        max_probes: Most grasps per object (the fewest a bank holds, if lower).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        source: ProfileBanks,
        *,
        grip: GripConfig | None = None,
        costs: CostConfig | None = None,
        max_probes: int = DEFAULT_MAX_PROBES,
    ) -> None:
        if not isinstance(source, ProfileBanks):
            raise TypeError(f"source must be a ProfileBanks (a bank per probe profile), got {type(source).__name__}")
        if source.prior is None:
            raise ValueError("the source's banks record no training prior: it is the belief before any grasp")
        self.source = source
        self.grip = grip or GripConfig()
        self.costs = costs or CostConfig()
        limit = min(max_probes, source.max_probes)
        if limit < 1:
            raise ValueError(f"max_probes={max_probes} must be >= 1")
        self.max_probes = limit
        self.profiles = source.profiles
        self._probe_cost = {p: source.probe_cost(p, self.costs) for p in self.profiles}
        n_p, bound = len(self.profiles), OBS_STIFFNESS_BOUND
        self.observation_space = spaces.Box(
            low=np.array([-bound, 0, 0, 0, 0, 0, 0] + [0] * n_p, dtype=np.float32),
            high=np.array([bound, bound, 1, 1, 1, limit, OBS_SHIFT_BOUND] + [limit] * n_p, dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Discrete(ACTIVE_FIRST_PROBE + n_p)
        self._obj = 0
        self._grasps: list[tuple[str, Belief]] = []
        self._fused: Belief | None = None
        self._done = False

    def _observe(self) -> np.ndarray:
        b = self._fused
        shift = 0.0 if b.shift is None else b.shift
        counts = [sum(1 for q, _ in self._grasps if q == p) for p in self.profiles]
        obs = np.array([b.stiffness_mean, b.std, *b.shape_probs, len(self._grasps), shift, *counts], dtype=np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _info(self, **extra: Any) -> dict[str, Any]:
        truth = self.source.truth(self._obj)
        return {
            "object": self._obj,
            "stiffness": truth.stiffness,
            "shape": truth.shape,
            "probes_used": len(self._grasps),
            "profiles": tuple(p for p, _ in self._grasps),
            **extra,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new object (``options={"object": i}`` to choose it); no grasp is made yet."""
        super().reset(seed=seed)
        self._obj = _chosen_object(self, options)
        self._grasps = []
        self._fused = self.source.prior
        self._done = False
        return self._observe(), self._info()

    def step(self, action: int):
        """Grip (0), abstain (1) or probe with profile ``action - 2``; the reward is minus the cost."""
        if self._fused is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode has terminated (the object was gripped or handed over): call reset()")
        if not self.action_space.contains(action):
            names = ", ".join(f"{ACTIVE_FIRST_PROBE + i} ({p})" for i, p in enumerate(self.profiles))
            raise ValueError(f"action {action!r} must be 0 (grip), 1 (abstain) or a probe: {names}")
        a = int(action)
        if a >= ACTIVE_FIRST_PROBE and len(self._grasps) < self.max_probes:
            profile = self.profiles[a - ACTIVE_FIRST_PROBE]
            self._grasps.append((profile, self.source.probe(self._obj, profile, len(self._grasps))))
            self._fused = fuse_profiles(self._grasps, self.source.prior, correlation=self.source.correlation)
            return self._observe(), -self._probe_cost[profile], False, False, self._info()
        # A grip, or a probe at the limit, grips at the grip rule's depth (a re-probe at the limit).
        decided = Abstain() if a == ACTIVE_ABSTAIN else Reprobe()
        n = len(self._grasps)
        depth, outcome = episode_step(decided, self._fused, n, n, self.source.truth(self._obj), self.grip, self)
        self._done = True
        reward = -realised_cost(outcome, 0, self.costs)  # the probes were paid as they were made
        return self._observe(), reward, True, False, self._info(outcome=outcome.value, depth_m=depth)


def _chosen_object(env: gym.Env, options: dict[str, Any] | None) -> int:
    """The object ``reset`` starts: ``options["object"]``, else one drawn from ``env.np_random``."""
    n = env.source.n_objects
    obj = (options or {}).get("object")
    if obj is None:
        obj = int(env.np_random.integers(n))
    if not 0 <= int(obj) < n:
        raise ValueError(f"object {obj} out of range 0..{n - 1}")
    return int(obj)


def register() -> None:
    """Register ``grasp_belief/Regrasp-v0``, ``-v1`` and ``ActiveRegrasp-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="decide.env:RegraspEnv")
    if ENV_ID_V1 not in gym.registry:
        gym.register(id=ENV_ID_V1, entry_point="decide.env:RegraspAbstainEnv")
    if ENV_ID_ACTIVE not in gym.registry:
        gym.register(id=ENV_ID_ACTIVE, entry_point="decide.env:ActiveRegraspEnv")

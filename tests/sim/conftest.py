"""Shared, session-scoped simulations so that each episode runs once per test session."""

import pytest

from sim.constants import SHAPES, SIZES
from sim.episode import EpisodeSpec, run_episodes
from sim.scene import Pose
from sim.splits import get_split, split_episodes

SWEEP_K = (1.0, 10.0, 50.0, 197.0)


@pytest.fixture(scope="session")
def sweep():
    """Noise-free episodes at the nominal pose for every shape, size and k in SWEEP_K."""
    specs = [EpisodeSpec(shape, size, k, Pose(), seed=0) for shape in SHAPES for size in SIZES for k in SWEEP_K]
    return {(r.spec.shape, r.spec.scale, r.spec.stiffness): r for r in run_episodes(specs)}


@pytest.fixture(scope="session")
def iid_first18():
    """The first 18 episodes of the iid split (pose 0, six stiffnesses, three shapes)."""
    return list(run_episodes(split_episodes(get_split("iid"), 18)))

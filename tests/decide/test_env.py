import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import decide
from decide import BankSource, RegraspEnv, realised_reward
from tests.decide.banks import synthetic_bank


@pytest.fixture
def env():
    return RegraspEnv(BankSource(synthetic_bank(n=30, seed=3)))


def test_passes_the_gymnasium_checker(env):
    check_env(env, skip_render_check=True)


def test_registered_on_import_and_made_by_id():
    made = gym.make(decide.ENV_ID, source=BankSource(synthetic_bank(n=5)))
    obs, info = made.reset(seed=0)
    assert obs.shape == (6,) and obs.dtype == np.float32 and "stiffness" in info


def test_return_equals_the_realised_reward_and_truth_stays_in_info(env):
    obs, info = env.reset(seed=1, options={"object": 7})
    assert info["object"] == 7 and obs[-1] == 1
    total, steps = 0.0, 0
    for action in (0, 0, 1):
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        steps += 1
    assert terminated and not truncated and info["probes_used"] == 3
    assert total == pytest.approx(realised_reward(info["outcome"], 3))


def test_reprobe_at_the_maximum_grips(env):
    env.reset(options={"object": 0})
    for _ in range(env.max_probes - 1):
        assert env.step(0)[2] is False
    _, _, terminated, _, info = env.step(0)
    assert terminated and info["probes_used"] == env.max_probes


def test_bad_use_is_refused(env):
    with pytest.raises(RuntimeError, match="reset"):
        env.step(1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 2"):
        env.step(2)
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"object": 99})

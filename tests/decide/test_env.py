import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import decide
from decide import BankSource, CostConfig, RegraspAbstainEnv, RegraspEnv, realised_cost, realised_reward
from tests.decide.banks import synthetic_bank, with_shift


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


@pytest.fixture
def env_v1():
    return RegraspAbstainEnv(BankSource(with_shift(synthetic_bank(n=30, seed=3), level=1.5, seed=4)))


def test_v1_passes_the_gymnasium_checker(env_v1):
    check_env(env_v1, skip_render_check=True)
    check_env(RegraspAbstainEnv(BankSource(synthetic_bank(n=10, seed=5))), skip_render_check=True)  # no scores


def test_v1_is_registered_and_observes_the_fused_shift_score():
    scored = with_shift(synthetic_bank(n=5), level=2.0, seed=1)
    made = gym.make(decide.ENV_ID_V1, source=BankSource(scored))
    assert made.action_space == gym.spaces.Discrete(3)
    obs, info = made.reset(seed=0, options={"object": 2})
    assert obs.shape == (7,) and obs.dtype == np.float32 and obs[-1] == np.float32(scored.shift[2, 0])
    obs, *_ = made.step(0)
    assert obs[-1] == np.float32((scored.shift[2, 0] + scored.shift[2, 1]) / 2)  # fused: the mean
    plain = gym.make(decide.ENV_ID_V1, source=BankSource(synthetic_bank(n=5)))
    assert plain.reset(seed=0)[0][-1] == 0.0  # no score: 0, as familiar
    v0 = gym.make(decide.ENV_ID, source=BankSource(scored))  # v0 keeps its contract
    assert v0.reset(seed=0)[0].shape == (6,) and v0.action_space == gym.spaces.Discrete(2)


@pytest.mark.parametrize("actions", [(2,), (0, 2), (0, 0, 1), (1,)])
def test_v1_return_is_minus_the_realised_cost(env_v1, actions):
    costs = CostConfig(c_abstain=0.25)
    env = RegraspAbstainEnv(env_v1.source, costs=costs)
    env.reset(options={"object": 4})
    total = 0.0
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
    assert terminated and not truncated and info["probes_used"] == len(actions)
    assert total == pytest.approx(-realised_cost(info["outcome"], len(actions), costs), abs=1e-12)
    if actions[-1] == 2:
        assert info["outcome"] == "abstain" and info["depth_m"] is None
        assert total == pytest.approx(-(len(actions) * costs.c_probe + 0.25))


@pytest.mark.parametrize("make", [RegraspEnv, RegraspAbstainEnv])
def test_a_terminated_episode_needs_a_reset(make):
    env = make(BankSource(synthetic_bank(n=5)))
    env.reset(seed=0)
    assert env.step(1)[2] is True
    with pytest.raises(RuntimeError, match="terminated"):
        env.step(0)
    env.reset(seed=1)
    assert env.step(1)[2] is True  # a new episode steps again


def test_v1_refuses_actions_outside_its_three(env_v1):
    env_v1.reset(seed=0)
    with pytest.raises(ValueError, match=r"action 3 must be 0 \(re-probe\), 1 \(grip\) or 2 \(abstain\)"):
        env_v1.step(3)

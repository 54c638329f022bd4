"""The shipped standard model on freshly simulated episodes (pose 0 of the iid split)."""

from pathlib import Path

import numpy as np
import pytest

from percept.checkpoint import load_checkpoint
from percept.evaluation import predict
from sim.episode import run_episodes
from sim.splits import get_split, split_episodes

MODEL = Path(__file__).resolve().parents[2] / "models" / "standard"
# Table 1's pre-touch phase runs to 0.4 s, but with the pose jitter some objects sit close
# enough that the fingers touch them from about 0.3 s (measured: 3 of these 21 episodes).
TOUCH_S = 0.3


@pytest.fixture(scope="module")
def shipped():
    model, meta = load_checkpoint(MODEL)
    results = list(run_episodes(split_episodes(get_split("iid"), 21)))
    obs = np.stack([r.obs for r in results])
    k = np.array([r.spec.stiffness for r in results])
    shape = np.array([("cylinder", "box", "sphere").index(r.spec.shape) for r in results])
    return predict(model, obs), k, shape, meta


def test_before_touch_the_model_returns_the_prior(shipped):
    (mu, var, probs, times), _, _, meta = shipped
    prior_mean, prior_std = meta["prior"]["k_mean"], np.sqrt(meta["prior"]["k_var"])
    early = times <= TOUCH_S
    assert early.sum() == 6
    assert np.all(np.abs(mu[:, early] - prior_mean) < 0.25 * prior_std)
    assert np.all(np.sqrt(var[:, early]) > 0.7 * prior_std)
    assert np.all(np.abs(probs[:, early] - 1 / 3) < 0.1)


def test_after_touch_the_model_is_sharp_and_right(shipped):
    (mu, var, probs, _), k, shape, meta = shipped
    prior_std = np.sqrt(meta["prior"]["k_var"])
    assert np.all(np.sqrt(var[:, -1]) < 0.5 * prior_std)
    assert (probs[:, -1].argmax(-1) == shape).mean() >= 0.95
    assert np.abs(mu[:, -1] - k).mean() < 0.5 * np.abs(meta["prior"]["k_mean"] - k).mean()

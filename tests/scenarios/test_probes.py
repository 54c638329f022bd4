from pathlib import Path

import gymnasium as gym
import pytest

import decide
from decide import BankSource, ProbeBank
from decide.env import BANKS_DIR, DEFAULT_BANK, DEFAULT_MODEL_NAME, DEFAULT_VAL_BANK
from scenarios.cli import main
from scenarios.probes import LiveSource, build_bank, model_fingerprint, model_label
from sim.splits import TUNING_SPLIT
from tests.percept.test_shipped_model import MODEL

DEFAULT_MODEL = MODEL.parent / DEFAULT_MODEL_NAME  # the default estimator, whose banks ship


@pytest.fixture(scope="module")
def tiny_bank(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    return build_bank("iid", MODEL, 2, data_dir=data, limit=3), data


def test_a_bank_probe_replayed_live_gives_the_same_belief(tiny_bank):
    bank, _ = tiny_bank
    assert bank.mean.shape == (3, 2) and bank.metadata["model_fingerprint"] == model_fingerprint(MODEL)
    live = LiveSource("iid", MODEL, n_objects=3)
    b, ref = live.probe(2, 1), bank.belief(2, 1)
    assert b.stiffness_mean == pytest.approx(ref.stiffness_mean, rel=1e-4)
    assert b.stiffness_var == pytest.approx(ref.stiffness_var, rel=1e-3)
    assert b.shape_probs == pytest.approx(ref.shape_probs, abs=1e-5)
    assert live.truth(2).stiffness == bank.stiffness[2]


def test_shipped_banks_match_the_shipped_model():
    for path in (DEFAULT_BANK, DEFAULT_VAL_BANK):
        bank = ProbeBank.load(path)
        assert bank.metadata["model_fingerprint"] == model_fingerprint(DEFAULT_MODEL)
        assert 0.0 <= bank.rho < 1.0 and bank.probes >= 3
    assert ProbeBank.load(DEFAULT_BANK).metadata["split"] == "iid"
    for path in (DEFAULT_BANK, DEFAULT_VAL_BANK):  # built with the model's familiarity: every grasp has a score
        bank = ProbeBank.load(path)
        assert bank.shift is not None and bank.metadata["epistemic"] and (bank.shift > 0).all()
    assert ProbeBank.load(DEFAULT_VAL_BANK).metadata["split"] == TUNING_SPLIT


def test_a_bank_names_its_model_from_the_working_directory_however_the_path_was_spelled(tmp_path, monkeypatch):
    (tmp_path / "models" / "tap").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert model_label(tmp_path / "models" / "tap") == "models/tap" == model_label("models/tap")
    assert model_label("./models/../models/tap") == "models/tap"
    elsewhere = tmp_path.parent / "their_models" / "m"
    assert model_label(elsewhere) == str(elsewhere)  # outside the checkout: as given


def test_shipped_banks_name_no_machines_folders():
    named = {path.name: ProbeBank.load(path).metadata.get("model") for path in sorted(BANKS_DIR.glob("*.npz"))}
    assert len(named) > 10
    assert not {n: m for n, m in named.items() if m is None or Path(m).is_absolute()}


def test_the_environment_defaults_to_the_shipped_bank():
    env = gym.make(decide.ENV_ID)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6,) and env.unwrapped.source.n_objects == BankSource(DEFAULT_BANK).n_objects


def test_closed_loop_main_job_on_the_shipped_banks(tmp_path, capsys):
    assert main(["closed-loop", "--out", str(tmp_path), "--bootstrap", "100"]) == 0
    out = capsys.readouterr().out
    for name in ("single-shot", "fixed-5", "threshold", "expected-cost", "oracle"):
        assert f"  {name} " in out
    assert f"tuned on {TUNING_SPLIT}" in out and "claims success" in out and "coverage after 3 grasps" in out
    assert (tmp_path / "closed_loop_W2.25.json").exists() and (tmp_path / "closed_loop_W2.25.png").exists()


def test_closed_loop_refuses_unknown_policies(tmp_path, capsys):
    assert main(["closed-loop", "--policies", "greedy", "--out", str(tmp_path)]) == 2
    assert "unknown policies ['greedy']" in capsys.readouterr().err


def test_live_closed_loop_runs_on_two_objects(tmp_path, capsys):
    argv = ["closed-loop", "--live", "2", "--policies", "single-shot,threshold", "--bootstrap", "20"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    assert "2 objects" in capsys.readouterr().out


class _RecordingRunner:
    """A ShardRunner that simulates here and records what it was given."""

    def __init__(self):
        self.calls = []

    def simulate_shards(self, shards, profile, object_model, on_episodes):
        from sim.episode import run_episodes

        for k, specs in enumerate(shards):
            self.calls.append(len(specs))
            results = list(run_episodes(specs, profile, object_model, workers=1))
            on_episodes(len(results))
            yield k, results

    cpus = 1

    def describe(self):
        return "here"


def test_first_grasps_fan_out_on_the_backend_and_give_the_lazy_beliefs():
    runner = _RecordingRunner()
    fetched = LiveSource("iid", MODEL, n_objects=2)
    assert fetched.fetch_first_grasps(runner) == 2 and runner.calls == [2]
    assert fetched.fetch_first_grasps(runner) == 0 and runner.calls == [2]  # nothing grasped twice, nor sent
    lazy = LiveSource("iid", MODEL, n_objects=2)
    for obj in (0, 1):
        assert fetched._cache[(obj, 0)] == lazy.probe(obj, 0)
    assert LiveSource("iid", MODEL, n_objects=1).fetch_first_grasps(None, workers=1) == 1  # local threads


def test_a_planners_re_grasps_are_fetched_in_rounds_of_every_object_and_match_the_lazy_loop():
    from decide import FixedProbesPlanner, GripConfig, ThresholdPlanner, run_policy

    runner = _RecordingRunner()
    fetched = LiveSource("iid", MODEL, n_objects=2, runner=runner)
    assert fetched.fetch_first_grasps() == 2
    loop = {"grip": GripConfig(), "max_probes": 3}
    assert fetched.prefetch(FixedProbesPlanner(2), **loop) == 2 and runner.calls == [2, 2]  # one round: both objects
    thorough = ThresholdPlanner(min_success=1.0, max_probes=3)  # never satisfied: every object to 3
    assert fetched.prefetch(thorough, **loop) == 2 and runner.calls == [2, 2, 2]
    assert fetched.prefetch(thorough, **loop) == 0 and runner.calls == [2, 2, 2]  # all made: nothing more
    lazy = LiveSource("iid", MODEL, n_objects=2)
    assert run_policy(thorough, fetched, **loop) == run_policy(thorough, lazy, **loop)
    with pytest.raises(ValueError, match="no grasp 0 of object 5"):
        fetched.fetch([(5, 0)])


def test_only_the_built_in_planners_are_prefetched_for():
    from decide import BankSource, CostConfig, FixedProbesPlanner, GripConfig, make_planner
    from scenarios.closed_loop import _run
    from tests.decide.banks import synthetic_bank

    class Recorded(BankSource):
        asked: list = []

        def prefetch(self, planner, **loop):
            self.asked.append(type(planner).__name__)
            return 0

    source = Recorded(synthetic_bank(n=4, probes=3))
    _run(FixedProbesPlanner(2), source, GripConfig(), CostConfig())
    _run(make_planner("examples.my_planner:MyPlanner"), source, GripConfig(), CostConfig())
    assert source.asked == ["FixedProbesPlanner"]  # a plug-in may keep state across objects: not re-run

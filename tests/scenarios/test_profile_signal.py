"""The profile-signal measurement: bands, intervals, the keep rule and the report."""

from types import SimpleNamespace

import numpy as np
import pytest

import scenarios.profile_signal as ps
from sim.constants import OBS_DIM, SENSED_SLICE


class _Split(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.stiffness)


def _fake_split(ks: np.ndarray, gain: float, rng: np.random.Generator, steps: int = 2200) -> _Split:
    """Grasps whose joint angles move with log k by ``gain`` (a profile's signal) plus scatter."""
    n = len(ks)
    obs = np.zeros((n, steps, OBS_DIM), dtype=np.float32)
    signal = gain * np.log(ks)[:, None, None] + 0.05 * rng.standard_normal((n, 1, 1))
    obs[:, :, SENSED_SLICE] = signal + 0.01 * rng.standard_normal((n, steps, SENSED_SLICE.stop - SENSED_SLICE.start))
    shape = np.arange(n) % 3
    return _Split(obs=obs, stiffness=ks.astype(np.float32), shape=shape)


@pytest.fixture
def fake_data(monkeypatch):
    rng = np.random.default_rng(0)
    gains = {"table1": 0.02, "stair": 0.2}  # stair's signal ten times stronger than its scatter

    def load(name, data_dir=None, limit=None, *, generate_missing=False, workers=None, profile):
        grid = (
            np.repeat([1.0, 3.0, 9.0, 30.0, 90.0, 190.0], 12)
            if name == "standard"
            else np.repeat([2.0, 7.5, 52.5, 196.0], 6)
        )
        return _fake_split(grid, gains[profile.name], rng)

    monkeypatch.setattr(ps, "load_split", load)
    monkeypatch.setattr(ps, "BOOT", 200)


def test_a_stronger_signal_is_found_to_add_information_in_every_band(fake_data):
    base, stair = (ps.measure_profile(name) for name in ("table1", "stair"))
    assert base.train_episodes == 72 and base.read_episodes == 24
    for reading in ("noise-free", "large noise"):
        for row in stair.bands[reading] + base.bands[reading]:
            assert row["lo"] <= row["mean"] <= row["hi"] and row["objects"] > 0
        assert stair.mae["noise-free"] < base.mae["noise-free"]
    added = ps.adds_information(stair, base)
    assert any("noise-free" in a for a in added)
    assert ps.adds_information(base, base) == []  # never below its own mean
    report = ps.format_report([base, stair])
    assert "| stair | 2.2 |" in report and "- stair:" in report


def test_the_report_files_are_written(fake_data, tmp_path):
    results = [ps.measure_profile(n) for n in ps.check_profiles(["stair"])]
    assert [r.profile for r in results] == ["table1", "stair"]
    paths = ps.write_report(results, tmp_path / "out")
    assert sorted(p.name for p in paths) == ["README.md", "profile_signal.json", "profile_signal.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_unknown_profiles_are_refused():
    with pytest.raises(ValueError, match="unknown profile 'gentle'"):
        ps.check_profiles(["stair", "gentle"])


def test_a_trained_estimator_is_read_beside_the_reference_on_its_own_profile_only(fake_data, tmp_path):
    import torch

    from percept.checkpoint import CheckpointError, save_checkpoint
    from percept.model import Estimator, EstimatorConfig

    torch.manual_seed(0)
    folder = tmp_path / "m"
    save_checkpoint(folder, Estimator(EstimatorConfig(hidden=8)), {"data": {"profile": "stair"}})
    stair = ps.measure_profile("stair", model=folder)
    assert list(stair.bands) == ["noise-free", "large noise", "estimator, noise-free", "estimator, large noise"]
    assert stair.model == str(folder) and all(v >= 0 for v in stair.per_k["estimator, large noise"].values())
    base = ps.measure_profile("table1")
    report = ps.format_report([base, stair])
    assert "## estimator, noise-free" in report and report.count("| table1 |") == 2  # the reference's tables only
    ps.plot([base, stair], tmp_path / "p.png")
    with pytest.raises(CheckpointError, match="probe profile 'stair'; the data were made with 'table1'"):
        ps.measure_profile("table1", model=folder)

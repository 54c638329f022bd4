"""Long work is announced before it starts, with an estimate at the measured rate; short work is not."""

import pytest

import sim.dataset
import sim.progress
from sim.profiles import CommandProfile, Phase, get_profile
from sim.progress import announce, simulation_seconds


def test_only_long_work_is_announced_with_its_estimate(capsys):
    assert simulation_seconds(4500, 2) == pytest.approx(4500 / 2.4)  # the full split on 2 cores
    assert simulation_seconds(4500, 2, steps=1100) == pytest.approx(4500 / 4.8)  # episodes half as long
    assert announce("simulating 4500 episodes", simulation_seconds(4500, 2), "measured", "skip it so") is True
    assert capsys.readouterr().err == "simulating 4500 episodes: about 31 min (measured). skip it so\n"
    assert announce("simulating 6 episodes", simulation_seconds(6, 2), "measured") is False
    assert capsys.readouterr().err == ""


class _Stop(Exception):
    pass


def test_generate_announces_what_it_will_simulate_before_simulating(tmp_path, monkeypatch, capsys):
    def run_episodes(*args, **kwargs):
        raise _Stop  # nothing is simulated here: the announcement has been made by then

    monkeypatch.setattr(sim.dataset, "run_episodes", run_episodes)
    monkeypatch.setattr(sim.progress, "LONG_WORK_S", 0.0)
    with pytest.raises(_Stop):
        sim.dataset.load_split("standard", tmp_path, 40, generate_missing=True, workers=2)
    err = capsys.readouterr().err
    assert f"simulating 40 episodes of split 'standard' into {tmp_path / 'standard.first40.npz'}: about 17 s" in err
    assert (
        "2.4 episodes/s of 2200 steps with 2 worker threads" in err and "grasp-belief generate --split standard" in err
    )
    with pytest.raises(_Stop):  # a 0.8 s profile's episodes take 0.8 / 2.2 of the time
        sim.dataset.load_split("standard", tmp_path, 40, generate_missing=True, workers=2, profile=get_profile("tap"))
    err = capsys.readouterr().err
    assert "about 6 s (6.6 episodes/s of 800 steps with 2 worker threads" in err and "--profile tap" in err
    unregistered = CommandProfile("probe", (Phase(0.0, 0.5, "hold", {}),), steps=550)  # a user's, not in PROFILES
    with pytest.raises(_Stop):
        sim.dataset.load_split("standard", tmp_path, 40, generate_missing=True, workers=2, profile=unregistered)
    assert "9.6 episodes/s of 550 steps" in capsys.readouterr().err
    with pytest.raises(_Stop):  # quiet callers stay quiet
        sim.dataset.generate("standard", data_dir=tmp_path, limit=40, workers=2, progress=False)
    assert capsys.readouterr().err == ""

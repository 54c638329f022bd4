import numpy as np
import pytest

from scenarios.cli import main
from sim.dataset import read_dataset


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["generate", "--split", "iid", "--limit", "500"], "--limit 500 must be in 1..210"),
        (["generate", "--split", "standard", "--limit", "1501"], "1..1500"),
    ],
)
def test_bad_limits_exit_with_a_clear_message(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_unknown_split_names_the_choices(capsys):
    with pytest.raises(SystemExit):
        main(["generate", "--split", "tiny"])
    err = capsys.readouterr().err
    assert "invalid choice: 'tiny'" in err and "'iid'" in err


def test_generate_writes_the_first_episodes_to_out(tmp_path, capsys):
    assert main(["generate", "--split", "val", "--limit", "2", "--out", str(tmp_path), "--workers", "2"]) == 0
    ds = read_dataset(tmp_path / "val.first2.npz")
    assert len(ds) == 2 and ds.metadata["split"]["name"] == "val"
    assert "2 of 240 episodes (partial)" in capsys.readouterr().out


def test_render_writes_snapshots_and_trajectories(tmp_path):
    import matplotlib.image as mpimg

    assert main(["render", "--out", str(tmp_path)]) == 0
    for name in (
        "snapshots.png",
        "snapshot_box.png",
        "snapshot_sphere.png",
        "snapshot_cylinder.png",
        "trajectories.png",
    ):
        img = mpimg.imread(tmp_path / name)
        assert img.ndim == 3 and img.shape[0] > 100
    # A snapshot is a scene, not a blank frame.
    snap = mpimg.imread(tmp_path / "snapshot_box.png")[..., :3]
    assert snap.std() > 0.05 and len(np.unique(snap.reshape(-1, 3), axis=0)) > 100


def test_demo_runs_the_main_job(tmp_path, capsys):
    assert main(["demo", "--limit", "3", "--data-dir", str(tmp_path / "data"), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "split 'iid': 3 of 210 episodes" in out
    assert out.count("N/m -> k =") == 3
    assert (tmp_path / "out" / "snapshots.png").exists() and (tmp_path / "out" / "beliefs_episode0.png").exists()

import numpy as np
import pytest

from percept.streaming import ChunkBelief
from percept.user_data import plot_beliefs, read_log, write_beliefs_csv
from sim.constants import CHANNELS


def test_csv_columns_are_read_by_name_in_any_order(tmp_path):
    obs = np.random.default_rng(0).normal(size=(7, 33)).astype(np.float32)
    order = list(reversed(range(33)))
    path = tmp_path / "log.csv"
    with path.open("w") as fh:
        fh.write(",".join(["time", *[CHANNELS[i] for i in order]]) + "\n")
        for t, row in enumerate(obs):
            fh.write(",".join([str(t), *[repr(float(row[i])) for i in order]]) + "\n")
    np.testing.assert_array_equal(read_log(path), obs)


def test_npz_and_bad_logs(tmp_path):
    obs = np.zeros((5, 33), np.float32)
    np.savez(tmp_path / "ok.npz", obs=obs)
    assert read_log(tmp_path / "ok.npz").shape == (5, 33)
    np.savez(tmp_path / "narrow.npz", obs=np.zeros((5, 30)))
    with pytest.raises(ValueError, match=r"\(T, 33\)"):
        read_log(tmp_path / "narrow.npz")
    bad = obs.copy()
    bad[3, 12] = np.inf
    np.savez(tmp_path / "inf.npz", obs=bad)
    with pytest.raises(ValueError, match="step 3, channel qdot_ffj2"):
        read_log(tmp_path / "inf.npz")
    (tmp_path / "x.csv").write_text("q_ffj1,q_ffj2\n1,2\n")
    with pytest.raises(ValueError, match="missing columns"):
        read_log(tmp_path / "x.csv")
    with pytest.raises(ValueError, match="unknown log format"):
        read_log(tmp_path / "x.txt")


def test_beliefs_are_written_as_csv_and_png(tmp_path):
    beliefs = [ChunkBelief(i, 0.05 * (i + 1), 100.0 - i, 400.0 / (i + 1), (0.2, 0.5, 0.3), 0.9) for i in range(5)]
    text = write_beliefs_csv(beliefs, tmp_path / "b.csv").read_text().splitlines()
    assert text[0].startswith("chunk,time_s,stiffness_mean") and len(text) == 6
    assert text[2].split(",")[4] == "14.1421"  # std = sqrt(200)
    assert plot_beliefs(beliefs, tmp_path / "b.png", true_k=90, true_shape="box").stat().st_size > 1000

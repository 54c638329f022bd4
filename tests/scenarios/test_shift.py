import json

import numpy as np
import pytest

from percept.familiarity import Familiarity
from scenarios.cli import main


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny model trained on 10 standard episodes, and a data cache shared by the tests."""
    root = tmp_path_factory.mktemp("shift")
    data, model = root / "data", root / "model"
    argv = ["train", "--split", "standard", "--limit", "10", "--epochs", "2", "--hidden", "8", "--zero-rest", "200"]
    assert main([*argv, "--out", str(model), "--data-dir", str(data), "--device", "cpu"]) == 0
    return data, model


def test_familiarity_then_the_shift_report(tiny, tmp_path, capsys):
    data, model = tiny
    argv = ["familiarity", "--model", str(model), "--val", "val,shift_val", "--limit", "6", "--data-dir", str(data)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "flag threshold" in out and "val+noise" in out and "shift_val" in out
    fit = json.loads((model / "familiarity_fit.json").read_text())
    assert fit["validation"] == ["val", "shift_val"] and fit["by_part"]["val"]["episodes"] == 6
    assert (model / "familiarity.npz").exists()

    report = tmp_path / "report"
    argv = ["shift", "--model", str(model), "--split", "bigger", "--limit", "3", "--bootstrap", "20"]
    assert main([*argv, "--data-dir", str(data), "--out", str(report)]) == 0
    out = capsys.readouterr().out
    assert "shift-score AUROC (iid vs bigger)" in out
    result = json.loads((report / "shift_bigger.json").read_text())
    for kind in ("network", "epistemic"):
        assert set(result[kind]) == {"iid", "bigger"}
        assert set(result[kind]["bigger"]) >= {"mae", "coverage_90", "mean_z2", "r", "shape_accuracy"}
    assert 0.0 <= result["auroc"]["value"] <= 1.0 and result["episodes"] == {"iid": 3, "bigger": 3}
    assert result["complete"] is False
    assert result["familiarity"]["size_reading"] is None and result["familiarity"]["size_variance"] is None
    for png in result["figures"]:
        assert (report / png.split("/")[-1]).read_bytes()[:4] == b"\x89PNG"


def test_a_size_reading_joins_the_score_with_the_stored_references_kept(tiny, capsys):
    data, model = tiny
    argv = ["familiarity", "--model", str(model), "--val", "val,shift_val", "--limit", "6", "--data-dir", str(data)]
    assert main(argv) == 0
    before = Familiarity.load(model)
    capsys.readouterr()
    size = ["--reuse-reference", "--size-split", "shift_val", "--size-limit", "12", "--size-features", "sensors"]
    assert main([*argv, *size]) == 0
    out = capsys.readouterr().out
    assert "size reading: sensors on 12 shift_val episodes" in out
    after = Familiarity.load(model)
    assert after.size is not None and after.size.features == "sensors" and after.size.trained == (1.0, 1.0)
    np.testing.assert_array_equal(after.reference, before.reference)  # the nearest-neighbour part is kept
    fit = json.loads((model / "familiarity_fit.json").read_text())
    assert fit["size_reading"]["episodes"] == 12 and fit["size_reading"]["unit"] == after.size_unit > 0
    assert fit["by_part"]["shift_val"]["auroc_knn_vs_familiar"] is not None
    assert main([*argv, "--size-split", "bigger"]) == 2
    assert "'bigger' is a test split" in capsys.readouterr().err
    assert main([*argv, *size, "--size-variance", "5"]) == 2  # 12 validation episodes, few of them flagged
    assert "a size-aware variance needs at least 10" in capsys.readouterr().err
    assert main([*argv, "--size-variance", "5"]) == 2
    assert "give a size split as well" in capsys.readouterr().err
    assert main([*argv, "--reuse-reference", "--features", "q"]) == 2  # the stored references are of sensors
    assert "its stored familiarity has FamiliarityConfig(features='sensors'" in capsys.readouterr().err


def test_reusing_references_needs_a_stored_familiarity(tiny, tmp_path, capsys):
    import shutil

    data, model = tiny
    bare = tmp_path / "bare"
    shutil.copytree(model, bare, ignore=shutil.ignore_patterns("familiarity*"))
    argv = ["familiarity", "--model", str(bare), "--val", "val,shift_val", "--limit", "6", "--data-dir", str(data)]
    assert main([*argv, "--reuse-reference"]) == 2
    assert "no familiarity.npz to reuse the references of" in capsys.readouterr().err


def test_the_map_is_never_fitted_on_a_test_split(tiny, capsys):
    data, model = tiny
    assert main(["familiarity", "--model", str(model), "--val", "val,bigger", "--data-dir", str(data)]) == 2
    assert "'bigger' is a test split" in capsys.readouterr().err


def test_shift_refuses_unknown_splits_and_models_without_sigma(tiny, tmp_path, capsys):
    data, model = tiny
    with pytest.raises(SystemExit):
        main(["shift", "--model", str(model), "--split", "huge"])
    assert "invalid choice: 'huge'" in capsys.readouterr().err
    base = tmp_path / "baseline"
    argv = ["train", "--split", "standard", "--limit", "6", "--epochs", "1", "--hidden", "8", "--loss", "baseline"]
    assert main([*argv, "--out", str(base), "--data-dir", str(data), "--device", "cpu"]) == 0
    assert main(["shift", "--model", str(base), "--split", "bigger", "--limit", "3", "--data-dir", str(data)]) == 2
    assert "no sigma" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # refused as it is parsed
        main(["shift", "--model", str(model), "--split", "bigger", "--bootstrap", "0"])
    assert info.value.code == 2 and "argument --bootstrap: expected an integer >= 1, got '0'" in capsys.readouterr().err

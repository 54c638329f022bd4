import json

import numpy as np
import pytest

from scenarios.baseline_sweep import SweepConfig, quick, run_sweep
from scenarios.cli import main
from scenarios.paper import PAPER_TABLE3, PaperConfig, _compare_r
from tests.percept.test_shipped_model import MODEL


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("paper_data")


@pytest.fixture(scope="module")
def quick_report(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    argv = ["paper", "--quick", "--models", str(MODEL), "--out", str(out), "--data-dir", str(data_dir)]
    assert main(argv) == 0
    return out, argv


def test_quick_report_covers_every_test_split_with_the_papers_numbers(quick_report):
    out, _ = quick_report
    report = (out / "report.md").read_text()
    result = json.loads((out / "report.json").read_text())
    splits = result["models"]["standard"]["splits"]
    assert sorted(splits) == sorted(["iid", "bigger", "smaller", "small_noise", "large_noise", "offset_noise"])
    for split, paper_r in PAPER_TABLE3["standard"].items():
        r = splits[split]["metrics"]["r"]
        assert f"| standard | {split} | {paper_r:.3f} | {r['value']:.3f} [{r['lo']:.3f}, {r['hi']:.3f}] |" in report
    assert all(s["episodes"] == 6 for s in splits.values())
    assert "commit: `" in report and "MuJoCo 4" in report and "grasp-belief paper --quick" in report
    # Every figure the report links exists and is a PNG.
    links = [line[4:-1] for line in report.splitlines() if line.startswith("![](")]
    assert len(links) == 6 + 4 + 1  # estimates per split; touch, Figs. 12, 13, reliability; fused coverage
    for link in links:
        assert (out / link).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Figure 8: baseline sweep" in report and "Not in this report" in report
    # the distribution-shift section: every shifted split, the world ones included, network beside epistemic
    shift = result["models"]["standard"]["shift"]
    assert set(shift) == set(splits) | {"world_test", "world_offset", "world_beyond"}
    assert "## Distribution shift" in report and "| standard | world_beyond |" in report
    for split, sh in shift.items():
        assert "epistemic" in sh and sh["episodes"] == 6  # models/standard ships a familiarity
        assert split == "iid" or 0.0 <= sh["auroc"] <= 1.0


def test_quick_report_is_reproducible_byte_for_byte(quick_report, tmp_path):
    out, argv = quick_report
    argv = [*argv[:-4], "--out", str(tmp_path), *argv[-2:]]
    assert main(argv) == 0
    first = (out / "report.md").read_text().replace(str(out), "OUT")
    assert (tmp_path / "report.md").read_text().replace(str(tmp_path), "OUT") == first


def test_missing_full_model_is_named_not_silently_dropped(data_dir, tmp_path, capsys):
    cfg = PaperConfig.quick(models=(("standard", MODEL), ("full", tmp_path / "nowhere")), splits=("iid",))
    from scenarios.paper import run_paper

    result = run_paper(cfg.__class__(**{**cfg.__dict__, "out": tmp_path, "data_dir": data_dir}))
    assert result["missing_models"] == [{"model": "full", "path": str(tmp_path / "nowhere")}]
    assert "model `full`: not found at" in (tmp_path / "report.md").read_text()


def test_paper_refuses_training_or_unknown_splits():
    with pytest.raises(ValueError, match="not a test split"):
        PaperConfig(splits=("standard",))
    with pytest.raises(ValueError, match="unknown split 'huge'"):
        PaperConfig(splits=("huge",))


def test_comparison_with_the_paper_reads_the_interval():
    assert _compare_r({"value": 0.6, "lo": 0.55, "hi": 0.7}, 0.659) == "consistent"
    assert _compare_r({"value": 0.8, "lo": 0.75, "hi": 0.85}, 0.659) == "higher"
    assert _compare_r({"value": 0.3, "lo": 0.2, "hi": 0.4}, 0.659) == "lower"


def test_baseline_sweep_trains_every_alpha_then_resumes_without_training(data_dir, tmp_path, monkeypatch):
    cfg = quick(SweepConfig(runs_dir=tmp_path / "runs", alphas=(1e1, 1e-3), data_dir=data_dir))
    first = run_sweep(cfg, figure=tmp_path / "sweep.png", progress=False)
    assert [(r["loss"], r["alpha"]) for r in first["runs"]] == [("nll", None), ("baseline", 10.0), ("baseline", 1e-3)]
    for r in first["runs"]:
        assert r["epochs"] == 2 and 0 <= r["shape_accuracy"]["value"] <= 1 and np.isfinite(r["mae"]["value"])
    assert (tmp_path / "sweep.png").stat().st_size > 0

    import scenarios.baseline_sweep as sweep

    def forbidden(*args, **kwargs):
        raise AssertionError("finished runs must not be trained again")

    monkeypatch.setattr(sweep, "train_on_split", forbidden)
    assert run_sweep(cfg, progress=False) == first


def test_the_report_names_where_the_variance_was_calibrated_and_rescaled():
    from scenarios.paper import _calibration_text

    assert _calibration_text({}) is None
    assert _calibration_text({"split": "held-out"}) == "held-out"
    cal = {"split": "held-out", "rescale": {"variance_factor": 1.1031, "source": "val_log, 10 grasps per object"}}
    assert _calibration_text(cal) == "held-out, variances x 1.103 fitted on val_log, 10 grasps per object"

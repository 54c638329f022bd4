"""The active-probing comparison: synthetic banks of two profiles, one of them sharper at the soft end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from decide import CostConfig, GripConfig, ProbeBank, ProfileErrorModel, run_active_policy
from decide.env import BANKS_DIR
from scenarios.active import (
    DEFAULT_TEST_BANKS,
    DEFAULT_VAL_BANKS,
    K_BANDS,
    MAX_K_ROWS,
    SOFT_K,
    active_planner,
    compare_active,
    equal_cost,
    first_decisions,
    format_report,
    k_class,
    profile_banks,
    shipped_env,
    sources,
)
from scenarios.cli import main

PRIOR = {"k_mean": 60.0, "k_var": 1800.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}
KS = (3.0, 30.0, 100.0)


def _bank(
    profile: str | None, seed: int, soft_bias: float, rel_sd: float, n_per_k: int = 20, ks: tuple[float, ...] = KS
) -> ProbeBank:
    """Banks of the same objects (k in ``ks``, shapes in turn); ``soft_bias``: soft objects read that much too stiff."""
    rng = np.random.default_rng(seed)
    k = np.repeat(ks, n_per_k)
    shape = np.tile(np.arange(3), len(k) // 3 + 1)[: len(k)].astype(np.int8)
    grasps = 5
    bias = np.where(k <= SOFT_K, soft_bias, 0.0)[:, None] + 0.05 * rng.standard_normal((len(k), 1))
    sd = rel_sd * k[:, None] * np.ones((1, grasps))
    mean = k[:, None] * (1.0 + bias) + sd * rng.standard_normal((len(k), grasps))
    probs = np.full((len(k), grasps, 3), 0.02)
    probs[np.arange(len(k)), :, shape] = 0.96
    meta = {"prior": PRIOR, "rho": 0.3, "split": "synthetic"} | ({} if profile is None else {"profile": profile})
    return ProbeBank(k, shape, mean, sd**2, probs, np.zeros((len(k), grasps), dtype=np.uint64), meta)


@pytest.fixture(scope="module")
def pair():
    """Validation and test sources: table1 reads soft objects 60 % too stiff, stair reads them right."""
    val = profile_banks([_bank(None, 1, 0.6, 0.08), _bank("stair", 2, 0.0, 0.08)])
    test = profile_banks([_bank(None, 3, 0.6, 0.08), _bank("stair", 4, 0.0, 0.08)], val)
    return test, val


@pytest.fixture(scope="module")
def result(pair):
    test, val = pair
    return compare_active(test, val, n_boot=50)


def test_test_banks_take_the_validation_correlation(pair):
    test, val = pair
    assert test.correlation == val.correlation
    assert test.profiles == ("table1", "stair")


def test_active_drops_fewer_soft_objects_than_table1_alone(result):
    rows = {row["policy"].split(",")[0]: row for row in result["equal_cost"]}
    table1 = rows["threshold@table1"]
    assert table1["soft_drops"] > 0  # the biased profile drops soft objects
    assert table1["active"] is not None
    assert table1["active"]["soft_drops"] < table1["soft_drops"]


def test_every_read_lies_on_the_active_curve(result):
    curve = result["curves"]["active"]
    lo, hi = min(curve["failure"]), max(curve["failure"])
    for row in result["equal_cost"]:
        if row.get("active") is not None:
            assert lo - 1e-12 <= row["active"]["failure"] <= hi + 1e-12
            d = row["active_minus_policy"]
            assert d["failure_interval"][0] <= d["failure"] + 1e-12 or row["bootstrap_reads"] < 50


def test_first_decisions_cover_every_object(result, pair):
    test, _ = pair
    total = sum(d["objects"] for d in result["first_decisions"].values())
    assert total == test.n_objects
    for d in result["first_decisions"].values():
        assert sum(d["after_opening"].values()) == pytest.approx(1.0)


def test_many_distinct_k_are_reported_in_bands_and_a_small_grid_per_k():
    assert k_class(3.0, MAX_K_ROWS) == (3.0, "3")
    many = MAX_K_ROWS + 1
    assert k_class(1.04, many) == (0.0, f"< {K_BANDS[0]:g}")
    assert k_class(K_BANDS[0], many)[1] == f"{K_BANDS[0]:g}-{K_BANDS[1]:g}"  # a band holds its lower edge
    assert k_class(190.0, many) == (K_BANDS[-1], f">= {K_BANDS[-1]:g}")
    keys = [k_class(k, many)[0] for k in np.geomspace(1.0, 197.0, 40)]
    assert keys == sorted(keys) and len(set(keys)) == len(K_BANDS) + 1


def test_first_decisions_of_many_stiffnesses_fall_into_bands_that_hold_every_object():
    from decide import Outcome
    from decide.active import ActiveResult

    ks = tuple(float(k) for k in np.geomspace(1.1, 190.0, MAX_K_ROWS + 3))
    banks = [_bank(p, seed, 0.0, 0.08, n_per_k=3, ks=ks) for seed, p in enumerate((None, "stair"))]
    source = profile_banks(banks)
    results = [
        ActiveResult(i, 2, 0.01, Outcome.SUCCESS, 0.1, profiles=("stair", "table1" if i % 2 else "stair"))
        for i in range(source.n_objects)
    ]
    fd = first_decisions(results, source)
    assert list(fd) == [label for _, label in sorted({k_class(k, len(ks)) for k in ks})]
    assert len(fd) < len(ks) and sum(d["objects"] for d in fd.values()) == source.n_objects
    for d in fd.values():
        assert d["opening"]["stair"] == 1.0
        assert d["after_opening"]["stair"] + d["after_opening"]["table1"] == pytest.approx(1.0)


def test_report_names_the_comparisons(result):
    text = format_report(result, "synthetic", "synthetic_val")
    assert "At equal mean probe cost" in text
    assert "threshold@stair" in text and "expected-cost@table1" in text and "lookahead@stair" in text


def test_lookahead_alone_probes_its_one_profile_and_is_set_beside_active(result, pair):
    test, val = pair
    assert {"lookahead@table1", "lookahead@stair"} <= set(result["curves"]) & set(result["with_abstain"])
    policies = [row["policy"] for row in result["equal_cost"]]
    assert any(p.startswith("lookahead@stair at the probe price") for p in policies)
    errors = ProfileErrorModel.fit(val)
    for p in test.profiles:
        planner = active_planner(test, errors, 0.05, CostConfig(), GripConfig(), True, profiles=[p])
        runs = run_active_policy(planner, test, max_probes=test.max_probes)
        assert all(set(r.profiles) <= {p} for r in runs) and any(r.profiles for r in runs)


def test_mismatched_profiles_are_refused(pair):
    test, val = pair
    with pytest.raises(ValueError, match="profiles"):
        compare_active(test.select(["table1"]), val)


def test_equal_cost_without_reach_says_so(result, pair):
    from scenarios.active import Curve

    # A point far beyond the active curve's costs cannot be read.
    active = Curve("active", [0.0], np.zeros((1, 4)), np.zeros((1, 4), bool), np.zeros((1, 4), bool))
    far = Curve("far", [0.0], np.full((1, 4), 9.0), np.zeros((1, 4), bool), np.zeros((1, 4), bool))
    rows = equal_cost({"active": active, "far": far}, {"far": ("far", 0)}, n_boot=5)
    assert rows[0]["active"] is None


def test_cli_writes_the_report(tmp_path):
    paths, banks = [], []
    for name, bank in (
        ("val_t", _bank(None, 1, 0.6, 0.08)),
        ("val_s", _bank("stair", 2, 0.0, 0.08)),
        ("test_t", _bank(None, 3, 0.6, 0.08)),
        ("test_s", _bank("stair", 4, 0.0, 0.08)),
    ):
        paths.append(bank.save(tmp_path / f"{name}.npz"))
        banks.append(bank)
    out = tmp_path / "out"
    code = main(
        ["active", "--val", f"{paths[0]},{paths[1]}", "--test", f"{paths[2]},{paths[3]}", "--bootstrap", "20"]
        + ["--window", "1.8", "--out", str(out)]
    )
    assert code == 0
    data = json.loads((out / "active.json").read_text())
    assert data["profiles"] == ["table1", "stair"]
    assert data["window"] == 1.8
    # the opening's validation cost per candidate, the tolerance it was chosen with, and the choice itself
    costs = data["opening_validation_costs"]
    assert list(costs) == ["own choice", "table1", "stair"]
    assert data["opening_tolerance"] == pytest.approx(1.0 / banks[0].n_objects)  # c_fail / validation objects
    chosen = costs["own choice" if data["opening"] is None else data["opening"]]
    assert all(chosen <= c + data["opening_tolerance"] for c in costs.values())
    assert "validation expected cost per opening" in (out / "README.md").read_text()
    assert (out / "active_curves.png").stat().st_size > 0
    assert (out / "active_first_probe.png").stat().st_size > 0
    assert data["reading_calibration"]["profiles"] == ["table1", "stair"]  # calibrated by default
    args = ["active", "--val", f"{paths[0]},{paths[1]}", "--test", f"{paths[2]},{paths[3]}", "--bootstrap", "5"]
    assert main([*args, "--calibration", "none", "--out", str(tmp_path / "raw")]) == 0
    assert json.loads((tmp_path / "raw" / "active.json").read_text())["reading_calibration"] is None
    assert data["reading_calibration"]["two_sided"] is True and "narrowed or widened" in (out / "README.md").read_text()
    assert main([*args, "--calibration", "scale", "--out", str(tmp_path / "scale")]) == 0
    scale = json.loads((tmp_path / "scale" / "active.json").read_text())["reading_calibration"]
    assert scale["two_sided"] is True and {b for row in scale["var_exponent"] for b in row} == {1.0}
    assert main([*args, "--calibration", "widen", "--out", str(tmp_path / "widen")]) == 0
    widen = json.loads((tmp_path / "widen" / "active.json").read_text())["reading_calibration"]
    assert widen["two_sided"] is False and min(min(r) for r in widen["var_log_scale"]) >= 0.0
    assert "only widened" in (tmp_path / "widen" / "README.md").read_text()
    assert main([*args, "--calibration", "reading-shape", "--out", str(tmp_path / "shape")]) == 0
    shaped = json.loads((tmp_path / "shape" / "active.json").read_text())["reading_calibration"]
    assert shaped["by_shape"] is True
    assert shaped["profiles"] == [f"{p}|{s}" for p in ("table1", "stair") for s in ("cylinder", "box", "sphere")]
    assert "`decide.ShapeReadingCalibration`, per profile and shape" in (tmp_path / "shape" / "README.md").read_text()
    assert data["horizon"] == 5  # the banks' grasps per object by default
    assert main([*args, "--horizon", "1", "--out", str(tmp_path / "one")]) == 0
    assert json.loads((tmp_path / "one" / "active.json").read_text())["horizon"] == 1
    assert data["success_calibration"] is None  # off by default
    assert main([*args, "--success-map", "--out", str(tmp_path / "mapped")]) == 0
    mapped = json.loads((tmp_path / "mapped" / "active.json").read_text())["success_calibration"]
    assert mapped["profiles"] == ["table1", "stair"] and all(len(r) >= 1 for r in mapped["rates"])
    assert "`decide.SuccessCalibration`" in (tmp_path / "mapped" / "README.md").read_text()
    with pytest.raises(SystemExit):
        main([*args, "--horizon", "0", "--out", str(tmp_path / "zero")])


def test_cli_names_an_unknown_bank(tmp_path, capsys):
    code = main(["active", "--val", "val_log_standard", "--test", "no_such_bank", "--out", str(tmp_path)])
    assert code == 2
    assert "no_such_bank" in capsys.readouterr().err


def test_the_opening_is_the_cheapest_on_validation(pair):
    from decide import CostConfig, GripConfig, ProfileErrorModel
    from scenarios.active import _run, active_planner, tune_opening

    _, val = pair
    errors, grip, costs = ProfileErrorModel.fit(val), GripConfig(), CostConfig()
    chosen = tune_opening(val, errors, grip, costs)

    def cost(opening):
        res = _run(active_planner(val, errors, costs.c_probe, costs, grip, True, opening), val, grip, costs)
        return float(np.mean([r.cost for r in res]))

    costs_of = {o: cost(o) for o in (None, *val.profiles)}
    tol = costs.c_fail / val.n_objects
    assert all(costs_of[chosen] <= c + tol for c in costs_of.values())  # cheapest, within one object's failure
    if chosen is not None:  # a forced opening must beat the planner's own choice by more than that
        assert costs_of[chosen] < costs_of[None] - tol
    exact = tune_opening(val, errors, grip, costs, tolerance=0.0)
    assert all(costs_of[exact] <= c + 1e-12 for c in costs_of.values())
    # a tolerance wider than every difference keeps the planner's own choice
    assert tune_opening(val, errors, grip, costs, tolerance=10.0) is None
    with pytest.raises(ValueError, match="tolerance"):
        tune_opening(val, errors, grip, costs, tolerance=-1.0)


def test_sources_join_banks_of_one_profile_and_calibrate_both_sides():
    vals = [_bank(None, 1, 0.6, 0.08), _bank("stair", 2, 0.0, 0.08), _bank(None, 5, 0.6, 0.08, n_per_k=10)]
    vals.append(_bank("stair", 6, 0.0, 0.08, n_per_k=10))
    tests = [_bank(None, 3, 0.6, 0.08), _bank("stair", 4, 0.0, 0.08)]
    test, val, calibration = sources(tests, vals)
    assert val.n_objects == 90 and test.n_objects == 60 and calibration.profiles == ("table1", "stair")
    soft = np.array([test.truth(i).stiffness <= SOFT_K for i in range(test.n_objects)])
    read = np.array([tests[0].mean[i, 0] for i in range(test.n_objects)])
    calibrated = np.array([test.probe(i, "table1", 0).stiffness_mean for i in range(test.n_objects)])
    # table1 reads the soft objects 60 % too stiff; calibrated, the bias is mostly gone
    assert np.mean(read[soft]) > 1.5 * 3.0 and abs(np.mean(calibrated[soft]) / 3.0 - 1.0) < 0.25
    assert test.correlation == val.correlation
    raw_test, raw_val, none = sources(tests, vals, calibrate=False)
    assert none is None and raw_test.probe(0, "table1", 0).stiffness_mean == pytest.approx(read[0])
    result = compare_active(test, val, n_boot=20, calibration=calibration)
    assert result["reading_calibration"]["profiles"] == ["table1", "stair"]
    assert "calibrated against its own reading" in format_report(result, "t", "v")


def test_the_curve_takes_the_opening_tuned_at_each_of_its_prices(result, pair):
    from dataclasses import replace

    from decide import CostConfig, GripConfig, ProfileErrorModel
    from scenarios.active import ACTIVE_PROBE_PRICES, curves, tune_opening

    test, val = pair
    entries = result["curve_openings"]
    assert [e["c_probe"] for e in entries] == list(ACTIVE_PROBE_PRICES)
    named = {e["c_probe"]: (None if e["opening"] == "own choice" else e["opening"]) for e in entries}
    assert named[result["costs"]["c_probe"]] == result["opening"]  # the operating point's own tuning
    errors, grip, costs = ProfileErrorModel.fit(val), GripConfig(), CostConfig()
    for c in (ACTIVE_PROBE_PRICES[0], ACTIVE_PROBE_PRICES[-1]):
        assert named[c] == tune_opening(val, errors, grip, replace(costs, c_probe=c))
    assert "Along its curve the opening is tuned" in format_report(result, "t", "v")
    with pytest.raises(ValueError, match="one opening per price"):
        curves(test, errors, grip, costs, ["tap"])


def test_the_comparison_records_the_look_ahead_it_ran_and_one_step_is_the_planners_own(pair, result):
    test, val = pair
    assert result["horizon"] == test.max_probes == 5
    assert "best plan of up to 5 more grasps" in format_report(result, "t", "v")
    one = compare_active(test, val, n_boot=20, horizon=1)
    assert one["horizon"] == 1 and "one more grasp of it (the one-step" in format_report(one, "t", "v")
    with pytest.raises(ValueError, match="horizon"):
        compare_active(test, val, n_boot=20, horizon=0)


def test_the_shipped_env_is_the_comparisons_calibrated_source():
    env = shipped_env(max_probes=3)
    source = env.unwrapped.source
    assert source.profiles == ("table1", "stair", "quickstair", "tap", "easeoff") and env.unwrapped.max_probes == 3
    want, _, _ = sources(
        [BANKS_DIR / f"{n}.npz" for n in DEFAULT_TEST_BANKS], [BANKS_DIR / f"{n}.npz" for n in DEFAULT_VAL_BANKS]
    )
    raw = ProbeBank.load(BANKS_DIR / "iid_tap.npz").belief(7, 1)
    assert source.probe(7, "tap", 1) == want.probe(7, "tap", 1) != raw
    assert source.correlation == want.correlation
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    shaped = shipped_env(by_shape=True).unwrapped.source
    by_shape, _, _ = sources(
        [BANKS_DIR / f"{n}.npz" for n in DEFAULT_TEST_BANKS],
        [BANKS_DIR / f"{n}.npz" for n in DEFAULT_VAL_BANKS],
        by_shape=True,
    )
    assert shaped.probe(7, "tap", 1) == by_shape.probe(7, "tap", 1) != want.probe(7, "tap", 1)


def test_a_sweep_run_object_by_object_is_each_planner_run_alone(pair):
    from scenarios.active import _runs, expected_cost_planner

    test, val = pair
    errors, grip = ProfileErrorModel.fit(val), GripConfig()
    costs = [CostConfig(c_probe=c) for c in (0.01, 0.05, 0.2)]
    planners = [active_planner(test, errors, c.c_probe, c, grip, True) for c in costs]
    planners.append(expected_cost_planner(test, "stair", 0.05, costs[1], grip, False))
    each = [*costs, costs[1]]
    swept = _runs(planners, test, grip, each)
    alone = [
        run_active_policy(pl, test, grip=grip, costs=c, max_probes=test.max_probes)
        for pl, c in zip(planners, each, strict=True)
    ]
    assert swept == alone
    assert len({tuple(r.cost for r in res) for res in swept}) > 1  # the settings differ: a real sweep

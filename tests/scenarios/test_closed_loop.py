import hashlib
import json
import re
from pathlib import Path

import pytest

from decide import BankSource, CostConfig, GripConfig, MixedSource, Outcome, ProbeBank, grip_outcome, grip_rule
from decide.env import DEFAULT_BANK, DEFAULT_MODEL_NAME, DEFAULT_VAL_BANK
from scenarios.cli import main
from scenarios.closed_loop import (
    TUNING_OBJECTIVES,
    best_setting,
    compare,
    equal_budget,
    parse_mix,
    resolve_bank,
    threshold_grid,
    tune_abstain,
    tune_threshold,
)
from sim.splits import TUNING_SPLIT
from tests.decide.banks import shifted_bank, synthetic_bank, with_shift


@pytest.fixture(scope="module")
def val():
    return BankSource(synthetic_bank(n=80, probes=4, rho=0.0, rel_sd=0.3, seed=1))


@pytest.mark.parametrize("objective", TUNING_OBJECTIVES)
def test_tuning_picks_the_best_setting_of_its_objective(val, objective):
    grip, costs = GripConfig(), CostConfig()
    curve = threshold_grid(val, grip, costs)
    tuned = tune_threshold(val, grip, costs, objective)
    row = next(r for r in curve if (r["min_success"], r["max_probes"]) == tuned)
    if objective == "cost":
        assert row["expected_cost"] == min(r["expected_cost"] for r in curve)
    else:  # the fewest probes among the settings within one object's worth of the least failure
        best, tol = min(r["failure"] for r in curve), 1 / val.n_objects
        assert row["failure"] <= best + tol
        assert row["mean_probes"] == min(r["mean_probes"] for r in curve if r["failure"] <= best + tol)


def test_a_failure_within_the_tolerance_is_a_tie_and_fewer_probes_win_it():
    from scenarios.closed_loop import best_setting

    curve = [
        {"min_success": 0.99, "max_probes": 10, "failure": 0.050, "mean_probes": 5.1, "expected_cost": 0.30},
        {"min_success": 0.99, "max_probes": 5, "failure": 0.052, "mean_probes": 3.2, "expected_cost": 0.21},
        {"min_success": 0.9, "max_probes": 5, "failure": 0.060, "mean_probes": 2.0, "expected_cost": 0.16},
    ]
    assert best_setting(curve, "failure") == (0.99, 10)
    assert best_setting(curve, "failure", 0.004) == (0.99, 5)
    assert best_setting(curve, "failure", 0.02) == (0.9, 5)
    assert best_setting(curve, "cost", 0.02) == (0.9, 5)
    with pytest.raises(ValueError, match="tolerance must be a finite failure rate >= 0"):
        best_setting(curve, "failure", -0.01)


def test_failure_tuning_reprobes_where_probes_help(val):
    # Independent, wide grasps: more probes lower the failure rate, so the failure-first
    # setting asks for more probes than the cost-first one.
    grip, costs = GripConfig(), CostConfig()
    curve = {(r["min_success"], r["max_probes"]): r for r in threshold_grid(val, grip, costs)}
    by_failure = curve[tune_threshold(val, grip, costs, "failure")]
    by_cost = curve[tune_threshold(val, grip, costs, "cost")]
    assert by_failure["failure"] < curve[(0.3, 4)]["failure"]
    assert by_failure["mean_probes"] >= by_cost["mean_probes"]


@pytest.mark.parametrize("policies", [("threshold",), ("single-shot",)])
def test_an_unknown_tuning_objective_is_refused(val, policies):
    with pytest.raises(ValueError, match="unknown tuning objective 'probes'"):
        compare(val, val, policies=policies, n_boot=0, tune="probes")


def test_the_cli_reports_what_threshold_was_tuned_for(tmp_path, capsys):
    argv = ["closed-loop", "--policies", "single-shot,threshold", "--bootstrap", "1", "--tune", "cost"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    from scenarios.closed_loop import FAR_VAL_MIX

    out = capsys.readouterr().out  # the default model's validation world: re-probing on its familiar part
    assert f"(tuned on {TUNING_SPLIT} for cost)" in out
    assert f"hand-over tuned on {FAR_VAL_MIX} for cost with failure <= 0.05 on each shifted source" in out
    assert re.search(r"expected-cost below (the break-even|[0-9.]+ success), above shift", out)
    assert main([*argv, "--val-bank", str(DEFAULT_VAL_BANK), "--out", str(tmp_path)]) == 0
    assert f"(tuned on {TUNING_SPLIT} for cost)" in capsys.readouterr().out


def test_every_grasp_a_bank_holds_is_available_to_the_planners():
    # More grasps than the planners' default maximum (5): the bound and the swept threshold use all.
    bank = BankSource(synthetic_bank(n=20, probes=7, rho=0.0, seed=2))
    result = compare(bank, bank, policies=("single-shot",), n_boot=0)
    assert result["all_probes"]["mean_probes"]["value"] == 7
    assert max(r["mean_probes"] for r in result["threshold_curve"]) == 7
    assert {r["max_probes"] for r in threshold_grid(bank, GripConfig(), CostConfig())} == {2, 3, 5, 7}


def test_expected_cost_is_compared_paired_with_the_cheapest_threshold(val):
    # Re-probing is compared without the hand-over (its own comparison: the abstain sweep).
    result = compare(val, val, policies=("expected-cost-no-abstain",), n_boot=50)
    ec = result["policies"]["expected-cost-no-abstain"]["expected_cost"]["value"]

    def check(e, rows):
        cheapest = min(rows, key=lambda r: (r["expected_cost"], r["min_success"], r["max_probes"]))
        assert (e["min_success"], e["max_probes"]) == (cheapest["min_success"], cheapest["max_probes"])
        assert e["difference"]["value"] == pytest.approx(ec - cheapest["expected_cost"])

    grid = result["threshold_grid"]
    check(result["expected_cost_vs_best_threshold"], grid)  # the cheapest over min_success x maximum
    per_max = result["expected_cost_vs_best_threshold_per_max"]
    assert [e["max_probes"] for e in per_max] == [2, 3, 4]
    for e in per_max:
        check(e, [r for r in grid if r["max_probes"] == e["max_probes"]])
    assert result["threshold_curve"] == [r for r in grid if r["max_probes"] == 4]


def test_expected_cost_is_also_compared_with_the_threshold_val_would_pick_for_cost(val):
    test = BankSource(synthetic_bank(n=60, probes=4, rho=0.3, rel_sd=0.2, seed=9))
    result = compare(test, val, policies=("expected-cost-no-abstain",), n_boot=50)
    tuned = result["expected_cost_vs_val_tuned_threshold"]
    setting = tune_threshold(val, GripConfig(), CostConfig(), "cost")
    assert (tuned["min_success"], tuned["max_probes"]) == setting
    row = next(r for r in result["threshold_grid"] if (r["min_success"], r["max_probes"]) == setting)
    ec = result["policies"]["expected-cost-no-abstain"]["expected_cost"]["value"]
    assert tuned["difference"]["value"] == pytest.approx(ec - row["expected_cost"])


def test_a_model_other_than_the_shipped_one_is_tuned_on_its_own_val_bank(tmp_path, capsys, monkeypatch):
    import scenarios.probes as probes

    built = []

    def fake_build(split, model, n, **kw):
        built.append((split, n, kw.get("rho")))
        return synthetic_bank(n=12, probes=n, rho=0.25 if split == TUNING_SPLIT else 0.1, seed=len(built))

    monkeypatch.setattr(probes, "build_bank", fake_build)
    monkeypatch.setattr(probes, "model_fingerprint", lambda model: "another model")
    argv = ["closed-loop", "--split", "iid", "--policies", "single-shot,threshold", "--bootstrap", "1"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    # the tuning split first (its rho then goes to the test bank), both with the comparison's grasps
    assert [(s, n) for s, n, _ in built] == [(TUNING_SPLIT, 10), ("iid", 10)] and built[1][2] == 0.25
    assert f"building a {TUNING_SPLIT} bank" in capsys.readouterr().out
    built.clear()
    assert main([*argv, "--val-split", "val", "--out", str(tmp_path)]) == 0
    assert [s for s, _, _ in built] == ["val", "iid"] and built[1][2] == 0.1


def test_equal_budget_reads_each_maximum_at_the_budget_and_keeps_the_best():
    def row(max_probes, probes, failure):
        return {"max_probes": max_probes, "min_success": 0.9, "mean_probes": probes, "failure": failure}

    fixed = {name: {"failure": {"value": v}} for name, v in (("fixed-2", 0.10), ("fixed-3", 0.08), ("fixed-5", 0.06))}
    grid = [row(2, 1.0, 0.3), row(2, 2.0, 0.1)]  # reaches 2 probes only
    grid += [row(3, 1.0, 0.3), row(3, 1.5, 0.12), row(3, 2.5, 0.04), row(3, 3.0, 0.05)]
    rows = equal_budget({"policies": fixed, "threshold_grid": grid})
    assert [r["policy"] for r in rows] == ["fixed-2", "fixed-3"]  # no curve reaches 5 probes
    two, three = rows
    # at 2: maximum 2 ends at 0.10, maximum 3 interpolates to 0.08 between 1.5 and 2.5
    assert two["threshold_max_probes"] == 3 and two["threshold_failure"] == pytest.approx(0.08)
    assert three["threshold_max_probes"] == 3 and three["threshold_failure"] == pytest.approx(0.05)
    assert two["fixed_failure"] == 0.10
    # without a fixed-N policy in the comparison there is nothing to set the budget by
    assert equal_budget({"policies": {}, "threshold_grid": grid}) == []


def test_replaying_every_order_keeps_the_objects_and_resolves_finer(val):
    once = compare(val, val, policies=("single-shot", "fixed-2", "threshold"), n_boot=50)
    every = compare(val, val, policies=("single-shot", "fixed-2", "threshold"), n_boot=50, orders="all")
    assert once["orders"] == 1 and every["orders"] == 4 and every["objects"] == once["objects"] == 80
    for name in ("single-shot", "fixed-2"):
        s = every["policies"][name]
        assert s["objects"] == 80 and s["episodes"] == 320
    # single-shot over every order: every stored grasp gripped on its own, once
    grip = GripConfig()
    fails = [
        grip_outcome(val.truth(i).stiffness, val.truth(i).shape, grip_rule(val.probe(i, j), grip).depth_m, grip)
        is not Outcome.SUCCESS
        for i in range(val.n_objects)
        for j in range(4)
    ]
    assert every["policies"]["single-shot"]["failure"]["value"] == pytest.approx(sum(fails) / 320)
    # the all-probes bound fuses every grasp, so the order cannot change it
    assert every["all_probes"]["failure"]["value"] == once["all_probes"]["failure"]["value"]
    with pytest.raises(ValueError, match="orders must be an integer"):
        compare(val, val, policies=("single-shot",), n_boot=0, orders="some")


def test_the_cli_refuses_bad_orders(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["closed-loop", "--orders", "0", "--out", str(tmp_path)])
    assert "expected 'all' or an integer >= 1, got '0'" in capsys.readouterr().err


def test_expected_cost_with_a_cheaper_probe_price_never_probes_less(val):
    from scenarios.closed_loop import EXPECTED_COST_PROBE_PRICES, expected_cost_curve

    curve = expected_cost_curve(val, GripConfig(), CostConfig())
    assert [r["probe_price"] for r in curve] == list(EXPECTED_COST_PROBE_PRICES)
    probes = [r["mean_probes"] for r in curve]  # prices ascend
    assert all(a >= b for a, b in zip(probes, probes[1:], strict=False)) and probes[0] > probes[-1]
    # the row at the shared c_probe is the policy (without the hand-over) itself, costed the same way
    result = compare(val, val, policies=("expected-cost-no-abstain",), n_boot=0)
    ec = result["policies"]["expected-cost-no-abstain"]
    row = next(r for r in curve if r["probe_price"] == CostConfig().c_probe)
    assert (row["failure"], row["mean_probes"]) == (ec["failure"]["value"], ec["mean_probes"]["value"])
    assert row["expected_cost"] == pytest.approx(ec["expected_cost"]["value"])


def test_equal_budget_reads_expected_costs_curve_where_it_reaches_the_budget():
    fixed = {"fixed-2": {"failure": {"value": 0.10}}, "fixed-3": {"failure": {"value": 0.08}}}
    grid = [
        {"max_probes": 3, "min_success": t, "mean_probes": n, "failure": f} for t, n, f in ((0.5, 1, 0.3), (1, 3, 0.05))
    ]
    ec = [{"probe_price": p, "mean_probes": n, "failure": f} for p, n, f in ((0.05, 1.0, 0.2), (0.001, 2.5, 0.04))]
    two, three = equal_budget({"policies": fixed, "threshold_grid": grid, "expected_cost_curve": ec})
    assert two["expected_cost_failure"] == pytest.approx(0.2 + (0.04 - 0.2) / 1.5)
    assert three["expected_cost_failure"] is None  # its curve ends at 2.5 probes


def test_a_bank_of_another_model_is_not_tuned_on_the_shipped_val_bank(tmp_path, capsys):
    bank = synthetic_bank(n=12, probes=3, seed=4)
    path = bank.with_metadata(model_fingerprint="another model").save(tmp_path / "other.npz")
    assert main(["closed-loop", "--bank", str(path), "--bootstrap", "1", "--out", str(tmp_path)]) != 0
    assert "give --val-bank FILE" in capsys.readouterr().err
    val = bank.with_metadata(model_fingerprint="another model").save(tmp_path / "val.npz")
    argv = ["closed-loop", "--bank", str(path), "--val-bank", str(val), "--policies", "single-shot,threshold"]
    assert main([*argv, "--bootstrap", "1", "--out", str(tmp_path)]) == 0


# The comparison on the banks shipped before the hand-over and the epistemic term (kept in
# tests/scenarios/data; the shipped banks are now built with standard's familiarity), as it
# stood before the hand-over (recorded from that code): the policies that never abstain,
# and every part of the report about re-probing, must give the same figures to the last bit.
# Digest: sha256 of the parts below (see _digest).
BANKS_BEFORE = Path(__file__).parent / "data"
# (digest, threshold tuned failure-first with exact ties as before, and with ties within one object)
BEFORE_THE_HAND_OVER = {
    1: ("cd92f6431d12cca1dfd7161aa7dbf2ac0fb47399d2e738b5a0b2f6342602d2c4", (0.93, 3), (0.9, 3)),
    2: ("eb8acd8e564a7182ea95b8a761815e72c99ff4b2fdbccd1080e8c942660fcc57", (0.95, 3), (0.93, 3)),
}
BEFORE_POLICIES_ORDERS_1 = {  # (failure, mean_probes, expected_cost) values with their intervals, n_boot = 200
    "single-shot": ((0.05714285714285714, 0.02857142857142857, 0.09047619047619047), (1.0, 1.0, 1.0)),
    "threshold-no-abstain": (
        (0.023809523809523808, 0.004761904761904762, 0.04773809523809526),
        (1.2857142857142858, 1.2, 1.380952380952381),
        (0.08809523809523839, 0.07044047619047653, 0.11338095238095272),
    ),
    "expected-cost-no-abstain": (
        (0.01904761904761905, 0.0, 0.0380952380952381),
        (1.1285714285714286, 1.0903571428571428, 1.1761904761904762),
        (0.07547619047619075, 0.056660714285714384, 0.09502380952380989),
    ),
}
_OLD_STATS = ("success", "crush", "drop", "failure", "mean_probes", "expected_cost")


def _digest(result):
    def rows(part, keys):
        return [[r[k] for k in keys] for r in result[part]]

    grid = ("min_success", "max_probes", "failure", "mean_probes", "expected_cost")
    parts = {
        "threshold_grid": rows("threshold_grid", grid),
        "threshold_grid_val": rows("threshold_grid_val", grid),
        "expected_cost_curve": rows("expected_cost_curve", ("probe_price", "failure", "mean_probes", "expected_cost")),
        "versus": [
            [e["min_success"], e["max_probes"], e["difference"]]
            for e in [
                result["expected_cost_vs_best_threshold"],
                result["expected_cost_vs_val_tuned_threshold"],
                *result["expected_cost_vs_best_threshold_per_max"],
            ]
        ],
        "value_check": result["expected_cost_value_check"],
        "reliability": result["success_reliability"],
        "all_probes": [result["all_probes"][k] for k in _OLD_STATS],
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


@pytest.mark.parametrize("orders", [1, 2])
def test_without_the_hand_over_the_shipped_banks_give_the_figures_of_before(orders):
    test = BankSource(BANKS_BEFORE / "iid_standard_before_familiarity.npz")
    val = BankSource(BANKS_BEFORE / "val_log_standard_before_familiarity.npz")
    result = compare(test, val, n_boot=200, orders=orders)
    digest, exact, tuned = BEFORE_THE_HAND_OVER[orders]
    assert _digest(result) == digest
    assert best_setting(result["threshold_grid_val"], "failure") == exact
    assert (result["threshold_min_success"], result["threshold_max_probes"]) == tuned
    if orders == 1:
        for name, stats in BEFORE_POLICIES_ORDERS_1.items():
            s = result["policies"][name]
            for key, want in zip(("failure", "mean_probes", "expected_cost"), stats, strict=False):
                assert (s[key]["value"], s[key]["lo"], s[key]["hi"]) == want, (name, key)
    for name in ("single-shot", "fixed-2", "fixed-5", "threshold-no-abstain", "expected-cost-no-abstain", "oracle"):
        assert result["policies"][name]["abstain"]["value"] == 0.0


def test_a_bound_on_the_shift_score_changes_nothing_where_there_are_no_scores(tmp_path):
    # A bank without scores, saved as schema 2: the bound is inert, the figures are the same.
    bank = synthetic_bank(n=40, probes=4, rho=0.2, seed=7)
    test = BankSource(ProbeBank.load(bank.save(tmp_path / "b.npz")))
    grip, costs = GripConfig(), CostConfig()
    for name, kw in (("threshold", {"min_success": 0.95, "abstain_below": 0.8}), ("expected-cost", {})):
        free = _run_named(name, test, grip, costs, kw)
        bounded = _run_named(name, test, grip, costs, kw | {"max_shift": 0.0})
        assert free == bounded


def _run_named(name, source, grip, costs, kw):
    from decide import make_planner, run_policy

    if name == "expected-cost":
        kw = kw | {"costs": costs, "rho": source.rho, "prior": source.prior}
    return run_policy(make_planner(name, grip=grip, **kw), source, grip=grip, costs=costs)


@pytest.fixture(scope="module")
def mixed():
    familiar = BankSource(with_shift(synthetic_bank(n=60, probes=4, rho=0.3, seed=1), seed=2))
    shifted = BankSource(shifted_bank(n=30, probes=4, rho=0.3, seed=3))
    test = MixedSource([("familiar", familiar, 0.8), ("shifted", shifted, 0.2)], 240, seed=0)
    val_f = BankSource(with_shift(synthetic_bank(n=50, probes=4, rho=0.3, seed=11), seed=12))
    val_s = BankSource(shifted_bank(n=25, probes=4, rho=0.3, seed=13))
    val = MixedSource([("familiar", val_f, 0.8), ("shifted", val_s, 0.2)], 200, seed=1)
    return test, val, compare(test, val, n_boot=100)


def test_a_mixed_world_reports_every_source_beside_the_pool(mixed):
    test, _, result = mixed
    assert result["mix"]["weights"] == {"familiar": 0.8, "shifted": 0.2} and result["mix"]["draws"] == 240
    assert list(result["sources"]) == ["familiar", "shifted"]
    for name, pooled in result["policies"].items():
        parts = [result["sources"][lab][name] for lab in ("familiar", "shifted")]
        assert sum(p["episodes"] for p in parts) == pooled["episodes"] == 240
        assert sum(p["objects"] for p in parts) == pooled["objects"] == result["objects"]
        for key in ("failure", "abstain", "mean_probes", "expected_cost"):  # the pool is the draws' mixture
            mixed_value = sum(p[key]["value"] * p["episodes"] for p in parts) / 240
            assert pooled[key]["value"] == pytest.approx(mixed_value, abs=1e-12)
    labels = [test.label_of(i) for i in range(240)]
    assert result["sources"]["shifted"]["single-shot"]["episodes"] == labels.count("shifted")


def test_in_a_mixed_world_the_shift_aware_planners_hand_the_unfamiliar_objects_over(mixed):
    _, _, result = mixed
    shifted, familiar = result["sources"]["shifted"], result["sources"]["familiar"]
    # tuned on the mixed validation world, which has shift scores: a bound is chosen
    assert result["threshold_max_shift"] is not None and result["expected_cost_max_shift"] is not None
    for name in ("threshold", "expected-cost"):
        assert shifted[name]["abstain"]["value"] > 0.9 and shifted[name]["failure"]["value"] < 0.05
        assert familiar[name]["abstain"]["value"] < 0.5
    for name in ("single-shot", "fixed-3", "threshold-no-abstain", "expected-cost-no-abstain"):
        assert shifted[name]["failure"]["value"] > 0.5  # confident and wrong: gripped anyway
    row = next(r for r in result["abstain_sweep"] if r["c_abstain"] == 0.3)
    for other, d in row["versus"]["expected-cost"].items():  # paired, below every policy without the hand-over
        assert d["hi"] < 0.0, other
    assert set(row["versus"]["expected-cost"]) == {
        "single-shot",
        "fixed-2",
        "fixed-3",
        "fixed-5",
        "threshold-no-abstain",
        "expected-cost-no-abstain",
    }


def test_the_report_sweeps_the_cost_of_abstaining(mixed):
    _, val, result = mixed
    sweep = result["abstain_sweep"]
    assert [r["c_abstain"] for r in sweep] == [0.1, 0.3, 0.5]
    main = next(r for r in sweep if r["c_abstain"] == result["costs"]["c_abstain"])
    for name in ("threshold", "expected-cost"):
        assert main["policies"][name] == result["policies"][name]  # the comparison's own row
        assert set(sweep[0]["sources"][name]) == {"familiar", "shifted"}
        rates = [r["policies"][name]["abstain"]["value"] for r in sweep]
        assert rates[0] >= rates[-1]  # dearer hand-overs, fewer of them
        costs = [r["policies"][name]["expected_cost"]["value"] for r in sweep]
        assert costs[0] < costs[-1]
    # each row's floor is what the validation world prefers at that cost
    for r in sweep:
        choice = tune_abstain(val, GripConfig(), [CostConfig(c_abstain=r["c_abstain"])], *_stage_1(result))[0][0]
        assert (choice["abstain_below"], choice["max_shift"]) == (
            r["threshold_abstain_below"],
            r["threshold_max_shift"],
        )
        assert choice["ec_max_shift"] == r["expected_cost_max_shift"]


def _stage_1(result):
    return result["threshold_min_success"], result["threshold_max_probes"]


def test_the_floor_is_tuned_for_cost_and_ties_keep_the_break_even(val):
    # Familiar validation objects without scores: no floor changes anything above some level,
    # and among equally cheap floors the break-even one (1 - c_abstain / c_fail) is kept.
    grip = GripConfig()
    (choice, rows), *_ = tune_abstain(val, grip, [CostConfig(c_abstain=0.25)], 0.9, 4)
    assert choice["max_shift"] is None and choice["ec_max_shift"] is None  # no scores: no bound tuned
    tried = [r for r in rows if r["planner"] == "threshold"]
    assert 0.75 in {r["abstain_below"] for r in tried}
    cheapest = min(r["expected_cost"] for r in tried)
    best = [r["abstain_below"] for r in tried if r["expected_cost"] == cheapest]
    assert choice["abstain_below"] == min(best, key=lambda f: abs(f - 0.75))


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("iid=0.8,bigger=0.3", "must sum to 1"),
        ("iid=0.5,bigger=0.5000001", "must sum to 1"),
        ("iid=1.0,bigger=0", "weight must be a number > 0"),
        ("iid=1.5,bigger=-0.5", "weight must be a number > 0"),
        ("iid=0.5,bigger=half", "'half' is not a number"),
        ("iid", "expected NAME=WEIGHT"),
        ("=1", "expected NAME=WEIGHT"),
        ("iid=0.5,iid=0.5", "names 'iid' twice"),
        ("", "expected NAME=WEIGHT"),
    ],
)
def test_bad_mixes_are_refused(text, fragment):
    with pytest.raises(ValueError, match=fragment):
        parse_mix(text)


def test_mix_names_resolve_to_the_shipped_banks_or_files(tmp_path):
    from decide.env import BANKS_DIR

    assert parse_mix("iid=0.8,bigger=0.1,smaller=0.1") == [("iid", 0.8), ("bigger", 0.1), ("smaller", 0.1)]
    assert resolve_bank("iid", BANKS_DIR, "standard") == BANKS_DIR / "iid_standard.npz"  # SPLIT for SPLIT_MODEL
    assert resolve_bank("iid_standard", BANKS_DIR) == BANKS_DIR / "iid_standard.npz"
    assert resolve_bank("iid", BANKS_DIR, DEFAULT_MODEL_NAME) == DEFAULT_BANK  # the default model's
    path = synthetic_bank(n=3, probes=2).save(tmp_path / "mine.json")
    assert resolve_bank(str(path), BANKS_DIR) == path
    known = (
        r"unknown bank 'nowhere'; known banks \(in .*, model 'standard'\): (.*, )?iid, (.*, )?iid_standard,"
        r" .*file's path"
    )
    with pytest.raises(ValueError, match=known):
        resolve_bank("nowhere", BANKS_DIR, "standard")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_bank(str(tmp_path / "missing.npz"), BANKS_DIR)


def test_the_cli_runs_a_mixed_world_and_writes_the_hand_over_report(tmp_path, capsys):
    a = with_shift(synthetic_bank(n=20, probes=3, rho=0.2, seed=1), seed=2).save(tmp_path / "a.npz")
    b = shifted_bank(n=10, probes=3, rho=0.2, seed=3).save(tmp_path / "b.json")
    val = with_shift(synthetic_bank(n=20, probes=3, rho=0.2, seed=4), seed=5).save(tmp_path / "val.npz")
    argv = ["closed-loop", "--mix", f"{a}=0.7,{b}=0.3", "--val-bank", str(val), "--mix-objects", "60"]
    argv += ["--policies", "single-shot,threshold,expected-cost,expected-cost-no-abstain", "--bootstrap", "20"]
    assert main([*argv, "--c-abstain", "0.2", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "60 draws of" in out and f"from {b}" in out and "c_abstain = 0.5" in out
    result = json.loads((tmp_path / "out" / "closed_loop_W2.25.json").read_text())
    assert result["costs"]["c_abstain"] == 0.2 and set(result["sources"]) == {str(a), str(b)}
    assert [r["c_abstain"] for r in result["abstain_sweep"]] == [0.1, 0.3, 0.5]
    assert (tmp_path / "out" / "closed_loop_W2.25_abstain.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (["--mix", "iid=0.8,nowhere=0.2"], "unknown bank 'nowhere'; known banks"),
        (["--mix", "iid=0.8,iid_standard=0.3"], "must sum to 1"),
        (["--mix", "iid=1", "--bank", str(DEFAULT_BANK)], "without --bank"),
        (["--c-abstain", "1.5"], r"c_abstain must be a cost in \(0, c_fail\]"),
        (["--c-abstain", "0"], r"c_abstain must be a cost in \(0, c_fail\]"),
    ],
)
def test_the_cli_refuses_bad_mixes_and_costs(tmp_path, capsys, extra, fragment):
    assert main(["closed-loop", *extra, "--bootstrap", "1", "--out", str(tmp_path)]) == 2
    assert re.search(fragment, capsys.readouterr().err)


def test_a_mixed_world_fuses_every_component_at_its_first_components_rho(tmp_path):
    from decide.env import BANKS_DIR
    from scenarios.closed_loop import mixed_source

    a = synthetic_bank(n=20, probes=3, rho=0.2, seed=1).save(tmp_path / "a.npz")
    b = synthetic_bank(n=20, probes=3, rho=0.6, seed=2).save(tmp_path / "b.npz")
    world = mixed_source(f"{a}=0.5,{b}=0.5", BANKS_DIR, n_objects=30)
    assert [s.rho for s in world.sources] == [pytest.approx(0.2)] * 2
    assert ProbeBank.load(b).rho == pytest.approx(0.6)  # the bank keeps its own


def test_the_hand_over_is_also_tried_at_the_models_own_flag_threshold():
    import numpy as np

    from decide.sources import ProbeOrders
    from scenarios.closed_loop import FLAG_PERCENTILE, familiar_flag

    familiar = with_shift(synthetic_bank(n=40, probes=4, seed=3), level=0.5)
    flag = np.percentile(familiar.shift, FLAG_PERCENTILE)
    assert familiar_flag(BankSource(familiar)) == pytest.approx(flag)
    assert familiar_flag(ProbeOrders(BankSource(familiar), 4)) == pytest.approx(flag)
    world = MixedSource([("f", BankSource(familiar), 0.8), ("s", BankSource(shifted_bank()), 0.2)], 50)
    assert familiar_flag(world) == pytest.approx(flag)  # the first component's, not the pool's
    assert familiar_flag(BankSource(synthetic_bank(n=5))) is None  # no scores: no bound from it
    rows = tune_abstain(world, GripConfig(), [CostConfig()], min_success=0.9, max_probes=2)[0][1]
    assert any(r.get("max_shift") == pytest.approx(flag) for r in rows)


def test_the_default_validation_world_is_used_where_its_banks_ship(tmp_path):
    from decide.env import BANKS_DIR
    from scenarios.closed_loop import DEFAULT_VAL_MIX, FAR_VAL_MIX, default_val_mix

    assert default_val_mix(BANKS_DIR, DEFAULT_MODEL_NAME) == FAR_VAL_MIX  # its beyond_val bank ships
    assert default_val_mix(BANKS_DIR, "standard") == DEFAULT_VAL_MIX  # no beyond_val bank of standard
    assert default_val_mix(BANKS_DIR, "full") is None  # no shift_val bank ships for it
    assert default_val_mix(tmp_path, DEFAULT_MODEL_NAME) is None


def test_shift_bounds_no_validation_score_exceeds_are_not_tried():
    import numpy as np

    familiar = with_shift(synthetic_bank(n=40, probes=4, seed=3), level=1.0, spread=0.05)
    top = float(np.max(familiar.shift))
    rows = tune_abstain(BankSource(familiar), GripConfig(), [CostConfig()], min_success=0.9, max_probes=2)[0][1]
    tried = {r["max_shift"] for r in rows if r["planner"] == "threshold"}
    assert None in tried and all(b is None or b < top for b in tried)  # 2.0, 3.0, 5.0 would act as None


def _capped_world(level=3.0):
    familiar = with_shift(synthetic_bank(n=60, probes=4, seed=5), level=1.0)
    shifted = BankSource(shifted_bank(n=60, probes=4, level=level))
    return MixedSource([("f", BankSource(familiar), 0.8), ("s", shifted, 0.2)], 80)


def test_worst_failure_is_the_largest_rate_over_the_components():
    from decide.closed_loop import ObjectResult
    from scenarios.closed_loop import worst_failure

    def res(outcome):
        depth = None if outcome == Outcome.ABSTAIN else 0.01
        return ObjectResult(obj=0, probes=1, depth_m=depth, outcome=outcome, cost=0)

    results = [res(Outcome.SUCCESS), res(Outcome.DROP), res(Outcome.CRUSH), res(Outcome.ABSTAIN), res(Outcome.SUCCESS)]
    assert worst_failure(results) == pytest.approx(0.4)
    assert worst_failure(results, ["a", "a", "b", "b", "b"]) == pytest.approx(0.5)
    assert worst_failure(results, ["a", "a", "b", "b", "b"], {"b"}) == pytest.approx(1 / 3)  # the shifted part
    assert worst_failure(results, ["a"] * 5, {"b"}) == 0.0
    with pytest.raises(ValueError, match="2 labels for 5 results"):
        worst_failure(results, ["a", "b"])


# Shifted objects scored far from the familiar ones (3: a bound hands them all over, the cheapest
# setting keeps any cap) or close to them (1.3: none of the bounds tried keeps 2 %).
@pytest.mark.parametrize("level", [3.0, 1.3])
def test_a_failure_cap_keeps_the_cheapest_setting_within_it_else_the_least_failing(level):
    world, cap = _capped_world(level), 0.02
    (free, free_rows), *_ = tune_abstain(world, GripConfig(), [CostConfig()], 0.9, 2)
    (choice, rows), *_ = tune_abstain(world, GripConfig(), [CostConfig()], 0.9, 2, max_failure=cap)
    assert "worst_failure" not in free_rows[0] and all("worst_failure" in r for r in rows)
    some_within = False
    for planner, keys in (
        ("threshold", ("abstain_below", "max_shift")),
        ("expected-cost", ("ec_max_shift", "ec_abstain_below")),
    ):
        tried = [r for r in rows if r["planner"] == planner]
        chosen = next(r for r in tried if all(r[k] == choice[k] for k in keys))
        within = [r for r in tried if r["worst_failure"] <= cap]
        some_within |= bool(within)
        if within:
            assert chosen["worst_failure"] <= cap
            assert chosen["expected_cost"] == min(r["expected_cost"] for r in within)
        else:  # none keeps it: the least failing
            assert chosen["worst_failure"] == min(r["worst_failure"] for r in tried)
    assert some_within == (level == 3.0)
    assert (choice == free) == (level == 3.0)  # kept by the cheapest: nothing changes; else the least failing
    # the same settings tried and costed alike
    assert [r["expected_cost"] for r in rows] == [r["expected_cost"] for r in free_rows]


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, float("nan"), True])
def test_a_failure_cap_must_be_a_probability_strictly_inside_0_1(bad):
    with pytest.raises(ValueError, match="max_failure must be a probability in"):
        tune_abstain(_capped_world(), GripConfig(), [CostConfig()], 0.9, 2, max_failure=bad)


def test_the_cap_binds_on_the_shifted_components_and_the_re_probing_knobs_on_the_familiar_one():
    from decide.sources import ProbeOrders
    from scenarios.closed_loop import _first_label, _labels, _planner, _run, familiar_part, worst_failure

    world = _capped_world()
    assert familiar_part(world) is world.sources[0] and familiar_part(world.sources[1]) is world.sources[1]
    assert _first_label(world) == "f" and _first_label(ProbeOrders(world.sources[0], 2)) is None
    (choice, rows), *_ = tune_abstain(world, GripConfig(), [CostConfig()], 0.9, 2, max_failure=0.02)
    ec = ("ec_max_shift", "ec_abstain_below")
    row = next(r for r in rows if r["planner"] == "expected-cost" and all(r[k] == choice[k] for k in ec))
    grip, costs = GripConfig(), CostConfig()
    results = _run(_planner("expected-cost", world, grip, costs, choice), world, grip, costs)
    labels = _labels(world)
    assert row["worst_failure"] == worst_failure(results, labels, {"s"})
    result = compare(world, world, policies=("threshold",), n_boot=0, orders=1, abstain_costs=(), max_failure=0.02)
    assert result["threshold_tuned_on"] == "synthetic" and result["abstain_max_failure"] == 0.02


def test_a_cap_binds_nothing_on_a_plain_validation_source():
    plain = BankSource(shifted_bank(n=60, probes=4, level=1.3))  # fails often: a cap on it would bind
    (free, _), *_ = tune_abstain(plain, GripConfig(), [CostConfig()], 0.9, 2)
    (capped, rows), *_ = tune_abstain(plain, GripConfig(), [CostConfig()], 0.9, 2, max_failure=0.02)
    assert capped == free and all(r["worst_failure"] == 0.0 for r in rows)
    result = compare(plain, plain, policies=("threshold",), n_boot=0, orders=1, abstain_costs=(), max_failure=0.02)
    assert result["abstain_max_failure"] is None  # not said where it cannot bind

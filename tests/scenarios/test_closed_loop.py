import pytest

from decide import BankSource, CostConfig, GripConfig, Outcome, grip_outcome, grip_rule
from scenarios.cli import main
from scenarios.closed_loop import TUNING_OBJECTIVES, compare, equal_budget, threshold_grid, tune_threshold
from sim.splits import TUNING_SPLIT
from tests.decide.banks import synthetic_bank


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
    else:
        best = min(r["failure"] for r in curve)
        assert row["failure"] == best
        assert row["mean_probes"] == min(r["mean_probes"] for r in curve if r["failure"] == best)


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
    argv = ["closed-loop", "--policies", "single-shot,threshold", "--bootstrap", "0", "--tune", "cost"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    assert f"(tuned on {TUNING_SPLIT} for cost)" in capsys.readouterr().out


def test_every_grasp_a_bank_holds_is_available_to_the_planners():
    # More grasps than the planners' default maximum (5): the bound and the swept threshold use all.
    bank = BankSource(synthetic_bank(n=20, probes=7, rho=0.0, seed=2))
    result = compare(bank, bank, policies=("single-shot",), n_boot=0)
    assert result["all_probes"]["mean_probes"]["value"] == 7
    assert max(r["mean_probes"] for r in result["threshold_curve"]) == 7
    assert {r["max_probes"] for r in threshold_grid(bank, GripConfig(), CostConfig())} == {2, 3, 5, 7}


def test_expected_cost_is_compared_paired_with_the_cheapest_threshold(val):
    result = compare(val, val, policies=("expected-cost",), n_boot=50)
    ec = result["policies"]["expected-cost"]["expected_cost"]["value"]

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
    result = compare(test, val, policies=("expected-cost",), n_boot=50)
    tuned = result["expected_cost_vs_val_tuned_threshold"]
    setting = tune_threshold(val, GripConfig(), CostConfig(), "cost")
    assert (tuned["min_success"], tuned["max_probes"]) == setting
    row = next(r for r in result["threshold_grid"] if (r["min_success"], r["max_probes"]) == setting)
    ec = result["policies"]["expected-cost"]["expected_cost"]["value"]
    assert tuned["difference"]["value"] == pytest.approx(ec - row["expected_cost"])


def test_a_model_other_than_the_shipped_one_is_tuned_on_its_own_val_bank(tmp_path, capsys, monkeypatch):
    import scenarios.probes as probes

    built = []

    def fake_build(split, model, n, **kw):
        built.append((split, n, kw.get("rho")))
        return synthetic_bank(n=12, probes=n, rho=0.25 if split == TUNING_SPLIT else 0.1, seed=len(built))

    monkeypatch.setattr(probes, "build_bank", fake_build)
    monkeypatch.setattr(probes, "model_fingerprint", lambda model: "another model")
    argv = ["closed-loop", "--split", "iid", "--policies", "single-shot,threshold", "--bootstrap", "0"]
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
    # the row at the shared c_probe is the policy itself, costed the same way
    result = compare(val, val, policies=("expected-cost",), n_boot=0)
    ec = result["policies"]["expected-cost"]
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
    assert main(["closed-loop", "--bank", str(path), "--bootstrap", "0", "--out", str(tmp_path)]) != 0
    assert "give --val-bank FILE" in capsys.readouterr().err
    val = bank.with_metadata(model_fingerprint="another model").save(tmp_path / "val.npz")
    argv = ["closed-loop", "--bank", str(path), "--val-bank", str(val), "--policies", "single-shot,threshold"]
    assert main([*argv, "--bootstrap", "0", "--out", str(tmp_path)]) == 0

import pytest

from decide import (
    BankSource,
    Grip,
    Outcome,
    Reprobe,
    make_planner,
    paired_cost_difference,
    run_object,
    run_policy,
    summarise,
)
from tests.decide.banks import synthetic_bank


@pytest.fixture(scope="module")
def source():
    return BankSource(synthetic_bank(n=200, rho=0.2, seed=2))


def test_oracle_always_succeeds_with_one_probe(source):
    results = run_policy(make_planner("oracle"), source)
    assert all(r.outcome is Outcome.SUCCESS and r.probes == 1 for r in results)
    s = summarise(results, n_boot=50)
    assert s["success"]["value"] == 1.0 and s["expected_cost"]["value"] == pytest.approx(0.05)


def test_fixed_planners_use_their_probes_and_more_probes_fail_less(source):
    single = summarise(run_policy(make_planner("single-shot"), source), n_boot=50)
    five = summarise(run_policy(make_planner("fixed-5"), source), n_boot=50)
    assert single["mean_probes"]["value"] == 1 and five["mean_probes"]["value"] == 5
    assert five["failure"]["value"] < single["failure"]["value"]
    for s in (single, five):
        for key in ("success", "failure", "expected_cost"):
            assert s[key]["lo"] <= s[key]["value"] <= s[key]["hi"]
        assert s["success"]["value"] + s["crush"]["value"] + s["drop"]["value"] == pytest.approx(1.0)


def test_a_reprobe_at_the_maximum_grips(source):
    class Always:
        def reset(self):
            pass

        def decide(self, belief, probes_used):
            return Reprobe()

    r = run_object(Always(), source, 0, max_probes=3)
    assert r.probes == 3 and r.depth_m > 0


def test_a_bad_action_is_refused(source):
    class Broken:
        def reset(self):
            pass

        def decide(self, belief, probes_used):
            return "grip"

    with pytest.raises(TypeError, match="expected Reprobe"):
        run_object(Broken(), source, 0)


def test_threshold_planner_spends_probes_where_they_are_needed(source):
    res = run_policy(make_planner("threshold", min_success=0.9), source)
    probes = [r.probes for r in res]
    assert 1 < sum(probes) / len(probes) < 5 and min(probes) == 1
    assert isinstance(make_planner("threshold").decide(source.probe(0, 0), 5), Grip)


def test_paired_cost_difference_of_a_policy_with_itself_is_zero_and_mismatches_are_refused(source):
    single = run_policy(make_planner("single-shot"), source)
    d = paired_cost_difference(single, single, n_boot=100)
    assert d == {"value": 0.0, "lo": 0.0, "hi": 0.0}
    with pytest.raises(ValueError, match="same objects"):
        paired_cost_difference(single, single[1:])


def test_paired_cost_difference_is_narrower_than_the_unpaired_intervals(source):
    # fixed-2 grips from the same first grasp plus one more: the costs are strongly paired.
    single = run_policy(make_planner("single-shot"), source)
    two = run_policy(make_planner("fixed-2"), source)
    d = paired_cost_difference(two, single, n_boot=400)
    a, b = summarise(two, n_boot=400)["expected_cost"], summarise(single, n_boot=400)["expected_cost"]
    assert d["value"] == pytest.approx(a["value"] - b["value"])
    assert d["lo"] <= d["value"] <= d["hi"]
    assert d["hi"] - d["lo"] < (a["hi"] - a["lo"]) + (b["hi"] - b["lo"])

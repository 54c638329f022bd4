import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import (
    Abstain,
    BankSource,
    CostConfig,
    Grip,
    GripConfig,
    Outcome,
    Reprobe,
    grip_rule,
    make_planner,
    paired_cost_difference,
    reprobe_value_check,
    run_object,
    run_policy,
    success_reliability,
    summarise,
)
from decide.closed_loop import ObjectResult, _per_episode
from tests.decide.banks import bayesian_bank, synthetic_bank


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


def _value_check(true_rho, planner_rho, n=2000):
    # Beliefs that are exact posteriors, so a matching preposterior is exact too; a tight grip
    # window (W = 1.5) makes a second grasp worth more than c_probe for some objects.
    src = BankSource(bayesian_bank(n=n, probes=2, rho=true_rho, seed=5))
    grip = GripConfig(window=1.5)
    ec = make_planner("expected-cost", rho=planner_rho, prior=src.prior, max_probes=2, grip=grip)
    return reprobe_value_check(ec, src, grip=grip, n_boot=300)


def test_the_preposterior_of_a_matching_model_predicts_the_realised_value_of_a_probe():
    v = _value_check(true_rho=0.3, planner_rho=0.3)["all"]
    r = v["realised"]
    assert v["objects"] == 2000 and r["value"] > 0.01  # a second grasp does save grips here
    assert r["lo"] <= v["predicted"] <= r["hi"]


def test_a_preposterior_that_ignores_shared_errors_over_values_the_probe():
    # The grasps share 90 % of their error; a planner told they are independent expects more.
    v = _value_check(true_rho=0.9, planner_rho=0.0)
    assert v["all"]["predicted"] > v["all"]["realised"]["hi"]
    assert v["reprobed"]["objects"] > 0 and v["reprobed"]["predicted"] > 0.05  # it only re-probes above c_probe


def test_the_value_check_refuses_what_it_cannot_check(source):
    with pytest.raises(TypeError, match="expected_drop"):
        reprobe_value_check(make_planner("single-shot"), source)
    one = BankSource(synthetic_bank(n=5, probes=1))
    with pytest.raises(ValueError, match="holds 1 grasps per object; the check needs 2"):
        reprobe_value_check(make_planner("expected-cost"), one)


def _reliability(shrink: float) -> dict:
    bank = bayesian_bank(n=2000, probes=1, seed=9)
    bank = dataclasses.replace(bank, var=bank.var / shrink)  # shrink > 1: an overconfident estimator
    return success_reliability(BankSource(bank), grip=GripConfig(window=1.5))


def test_exact_posteriors_claim_the_success_rate_they_realise():
    rel = _reliability(shrink=1.0)
    full = [b for b in rel["bins"] if b["objects"] >= 100]
    assert sum(b["objects"] for b in rel["bins"]) == 2000 and len(full) >= 2
    for b in full:  # within 4 binomial standard errors
        se = np.sqrt(b["predicted"] * (1 - b["predicted"]) / b["objects"])
        assert abs(b["realised"] - b["predicted"]) < 4 * se + 1e-3
        assert b["lo"] <= b["predicted"] <= b["hi"]


def test_an_overconfident_estimator_claims_more_success_than_it_gets():
    honest, over = _reliability(shrink=1.0), _reliability(shrink=9.0)
    claimed = sum(b["predicted"] * b["objects"] for b in over["bins"] if b["objects"]) / 2000
    realised = sum(b["realised"] * b["objects"] for b in over["bins"] if b["objects"]) / 2000
    assert claimed - realised > 0.2 and over["brier"] > honest["brier"]


def test_the_reliability_table_refuses_bad_bins_and_missing_grasps(source):
    with pytest.raises(ValueError, match="increasing probabilities"):
        success_reliability(source, edges=(0.0, 0.9, 0.5, 1.0))
    with pytest.raises(ValueError, match="holds 5 grasps per object; asked for 6"):
        success_reliability(source, probes_used=6)


class _HandOver:
    def __init__(self, n):
        self.n = n

    def reset(self):
        pass

    def decide(self, belief, probes_used):
        return Reprobe() if probes_used < self.n else Abstain()


def test_an_abstention_ends_the_object_without_a_grip(source):
    r = run_object(_HandOver(2), source, 3, costs=CostConfig(c_abstain=0.2))
    assert (r.outcome, r.probes, r.depth_m) == (Outcome.ABSTAIN, 2, None)
    assert r.cost == pytest.approx(2 * 0.05 + 0.2)


def test_abstentions_are_counted_apart_from_successes_and_failures(source):
    # Hand over every third object: its rates, and the others', add up separately.
    class Some:
        def reset(self):
            pass

        def decide(self, belief, probes_used):
            return Abstain() if self.obj % 3 == 0 else Grip(grip_rule(belief).depth_m)

    planner = Some()
    results = []
    for obj in range(source.n_objects):
        planner.obj = obj
        results.append(run_object(planner, source, obj))
    s = summarise(results, n_boot=100)
    handed = [r for r in results if r.outcome is Outcome.ABSTAIN]
    assert s["abstain"]["value"] == pytest.approx(len(handed) / len(results)) and len(handed) == 67
    assert s["failure"]["value"] == pytest.approx(s["crush"]["value"] + s["drop"]["value"])
    assert s["success"]["value"] + s["failure"]["value"] + s["abstain"]["value"] == pytest.approx(1.0)
    assert s["abstain"]["lo"] <= s["abstain"]["value"] <= s["abstain"]["hi"]
    gripped = summarise([r for r in results if r.outcome is not Outcome.ABSTAIN], n_boot=0)
    assert gripped["abstain"]["value"] == 0.0


def test_the_threshold_floor_only_turns_grips_into_hand_overs(source):
    base = run_policy(make_planner("threshold-no-abstain", min_success=0.95), source)
    floored = run_policy(make_planner("threshold", min_success=0.95, abstain_below=0.9), source)
    assert [r.probes for r in base] == [r.probes for r in floored]
    changed = [(a, b) for a, b in zip(base, floored, strict=True) if a.outcome != b.outcome]
    assert changed and all(b.outcome is Outcome.ABSTAIN for _, b in changed)


def test_with_honest_beliefs_the_hand_over_lowers_the_expected_cost():
    # Exact posteriors with a tight window: some objects stay uncertain after every grasp,
    # and for them handing over is cheaper than the grip they would have had.
    src = BankSource(bayesian_bank(n=1000, probes=3, rho=0.3, noise_sd=17.0, seed=7))
    grip, costs = GripConfig(window=1.5), CostConfig(c_abstain=0.2)
    kw = {"rho": 0.3, "prior": src.prior, "max_probes": 3, "grip": grip, "costs": costs}
    three = run_policy(make_planner("expected-cost", **kw), src, grip=grip, costs=costs)
    two = run_policy(make_planner("expected-cost-no-abstain", **kw), src, grip=grip, costs=costs)
    d = paired_cost_difference(three, two, n_boot=300)
    s = summarise(three, n_boot=0)
    assert d["hi"] < 0.0 and 0.1 < s["abstain"]["value"] < 0.5  # it hands over some objects, not all
    assert s["failure"]["value"] < summarise(two, n_boot=0)["failure"]["value"]


def test_the_oracle_never_abstains(source):
    assert summarise(run_policy(make_planner("oracle"), source), n_boot=0)["abstain"]["value"] == 0.0


def _rows(results):
    """summarise's per-episode table as it was first written, row by row (the reference)."""
    return np.array(
        [
            (
                r.outcome is Outcome.SUCCESS,
                r.outcome is Outcome.CRUSH,
                r.outcome is Outcome.DROP,
                r.outcome is Outcome.CRUSH or r.outcome is Outcome.DROP,
                r.outcome is Outcome.ABSTAIN,
                r.probes,
                r.cost,
            )
            for r in results
        ],
        dtype=float,
    )


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([*Outcome, "crush", "success"]),  # a plain string is no Outcome member: no flag
            st.integers(0, 12),
            st.floats(-1e6, 1e6, allow_nan=False),
            st.integers(0, 5),
        ),
        min_size=1,
        max_size=60,
    ),
    st.sampled_from([0, 7]),
)
def test_summaries_are_built_from_the_same_table_as_row_by_row(rows, n_boot):
    results = [ObjectResult(i, n, None, o, c, g) for i, (o, n, c, g) in enumerate(rows)]
    table = _per_episode(results)
    reference = _rows(results)
    assert table.flags.c_contiguous and table.dtype == reference.dtype
    assert np.array_equal(table, reference)
    assert table.mean(0).tolist() == reference.mean(0).tolist()
    summarise(results, n_boot=n_boot)  # runs on any of them

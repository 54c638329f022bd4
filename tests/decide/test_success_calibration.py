"""SuccessCalibration: the grip rule's claim mapped to the success rate it realises, per profile."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import (
    ActivePlanner,
    Belief,
    Grip,
    ProbeBank,
    ProfileBanks,
    ProfileCorrelation,
    ProfileErrorModel,
    SuccessCalibration,
)
from decide.success_calibration import leading_profile, profile_gains

from .banks import _bank
from .strategies import beliefs

PRIOR_META = {"k_mean": 99.0, "k_var": 3332.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}
PRIOR = Belief(99.0, 3332.0, (1 / 3, 1 / 3, 1 / 3))


def soft_bank(profile: str, reported_over_true: float, *, n=300, rel_sd=0.25, seed=0) -> ProbeBank:
    """Soft objects read with relative error ``rel_sd``, each grasp reporting ``reported_over_true`` times it."""
    rng = np.random.default_rng(seed)
    k = np.exp(rng.uniform(math.log(1.5), math.log(30.0), n))
    shape = rng.integers(0, 3, n)
    err = rel_sd * k[:, None]
    mean = k[:, None] + err * rng.normal(size=(n, 5))
    var = (reported_over_true * rel_sd * np.abs(mean)) ** 2
    return _bank(k, shape, mean, var, 0.9, {"split": "synthetic", "prior": PRIOR_META, "rho": 0.0, "profile": profile})


@pytest.fixture(scope="module")
def banks():
    # "wide" reports twice its error (its claims are too low), "narrow" half of it (too high).
    wide, narrow = soft_bank("wide", 2.0, seed=1), soft_bank("narrow", 0.5, seed=1)
    corr = ProfileCorrelation(("wide", "narrow"), ((0.0, 0.0), (0.0, 0.0)))
    return ProfileBanks([wide, narrow], correlation=corr)


@pytest.fixture(scope="module")
def fitted(banks):
    return SuccessCalibration.fit(banks)


def test_fit_maps_a_too_wide_belief_up_and_a_too_narrow_one_down(fitted):
    # Where each profile's claims lie: the wide one's from about 0.6, the narrow one's above 0.95.
    assert all(fitted.rate("wide", c) > c + 0.05 for c in (0.65, 0.7, 0.75, 0.8))
    assert all(fitted.rate("narrow", c) < c - 0.05 for c in (0.97, 0.98, 0.99))


def test_the_map_is_increasing_with_knots_at_strictly_increasing_claims(fitted):
    for x, y in zip(fitted.claims, fitted.rates, strict=True):
        assert all(b > a for a, b in zip(x, x[1:], strict=False))
        assert all(b >= a for a, b in zip(y, y[1:], strict=False))
        assert all(0.0 <= v <= 1.0 for v in (*x, *y))


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.0, 1.0), b=st.floats(0.0, 1.0))
def test_rate_is_monotone_and_within_the_end_knots(fitted, a, b):
    lo, hi = min(a, b), max(a, b)
    for p, rates in zip(fitted.profiles, fitted.rates, strict=True):
        assert fitted.rate(p, lo) <= fitted.rate(p, hi)
        assert rates[0] <= fitted.rate(p, lo) <= rates[-1]


def test_rate_is_linear_between_knots_and_held_beyond():
    cal = SuccessCalibration(("p",), ((0.2, 0.6),), ((0.5, 0.9),))
    assert cal.rate("p", 0.0) == 0.5 and cal.rate("p", 1.0) == 0.9
    assert cal.rate("p", 0.4) == pytest.approx(0.7)


def test_round_trip_through_json(fitted):
    again = SuccessCalibration.from_dict(json.loads(json.dumps(fitted.to_dict())))
    assert again == fitted


@pytest.mark.parametrize(
    ("claims", "rates", "match"),
    [
        (((0.5, 0.4),), ((0.5, 0.6),), "claims must be strictly increasing"),
        (((0.4, 0.5),), ((0.7, 0.6),), "rates must not decrease"),
        (((0.4, 1.5),), ((0.5, 0.6),), r"probabilities in \[0, 1\]"),
        (((0.4, math.nan),), ((0.5, 0.6),), "finite numbers"),
        (((0.4,),), ((0.5, 0.6),), "of one length"),
        ((), (), "one row per profile"),
    ],
)
def test_bad_rows_are_refused_with_the_profile_named(claims, rates, match):
    with pytest.raises(ValueError, match=match):
        SuccessCalibration(("p",), claims, rates)


def test_an_unknown_profile_is_refused(fitted):
    with pytest.raises(ValueError, match=r"no profile 'tap'; it was fitted on \['wide', 'narrow'\]"):
        fitted.rate("tap", 0.5)
    errors = ProfileErrorModel(("tap",), (0.0,), ((0.0,),))
    with pytest.raises(ValueError, match="no profile 'tap'"):
        ActivePlanner(errors, ProfileCorrelation.single("tap", 0.2), PRIOR, success=fitted)
    with pytest.raises(TypeError, match="success must be a SuccessCalibration"):
        ActivePlanner(errors, ProfileCorrelation.single("tap", 0.2), PRIOR, success={"tap": 1.0})
    with pytest.raises(TypeError, match="ProfileBanks"):
        SuccessCalibration.fit({"wide": None})


def test_leading_profile_is_the_one_of_most_likelihood_precision():
    grasps = [("a", Belief(10.0, 4.0, (1.0, 0.0, 0.0))), ("b", Belief(10.0, 1.0, (1.0, 0.0, 0.0)))]
    gains = profile_gains(grasps, None)
    assert gains == pytest.approx({"a": 0.25, "b": 1.0})
    assert leading_profile(gains) == "b"
    assert leading_profile(profile_gains(grasps[:1] * 5 + grasps[1:], None)) == "a"  # five of 0.25 outweigh one of 1
    assert leading_profile({"a": 1.0, "b": 1.0}) == "a"  # a tie: the first named
    assert leading_profile({}) is None
    # A grasp no sharper than the prior adds no precision and leads nothing.
    assert profile_gains([("a", Belief(10.0, 1e5, (1.0, 0.0, 0.0)))], PRIOR) == {}


# --- in the active planner --------------------------------------------------------------------------------

ERRORS = ProfileErrorModel(("wide", "narrow"), (math.log(2.0), math.log(30.0)), ((0.0, 2 * math.log(5.0)),) * 2)
CORR = ProfileCorrelation(("wide", "narrow"), ((0.3, 0.1), (0.1, 0.3)))
IDENTITY = SuccessCalibration(("wide", "narrow"), ((0.0, 1.0),) * 2, ((0.0, 1.0),) * 2)
GRASPED = st.lists(
    st.tuples(st.sampled_from(["wide", "narrow"]), beliefs(mean=(1.0, 60.0), var=(0.1, 400.0))), max_size=3
)


@settings(max_examples=40, deadline=None)
@given(belief=beliefs(mean=(1.0, 60.0), var=(0.1, 400.0)), grasps=GRASPED)
def test_an_identity_map_changes_no_decision(belief, grasps):
    plain = ActivePlanner(ERRORS, CORR, PRIOR)
    mapped = ActivePlanner(ERRORS, CORR, PRIOR, success=IDENTITY)
    assert mapped.decide(belief, grasps) == plain.decide(belief, grasps)
    assert mapped.net_savings(belief, grasps) == pytest.approx(plain.net_savings(belief, grasps), abs=1e-12)


def test_a_map_that_says_the_claims_are_too_low_grips_where_the_claim_alone_hands_over():
    belief = Belief(2.0, 1.5, (1.0, 0.0, 0.0))  # a soft reading, wide: the claim is about 0.55
    grasps = [("wide", belief)] * 5  # at the limit: grip or hand over
    assert type(ActivePlanner(ERRORS, CORR, PRIOR).decide(belief, grasps)).__name__ == "Abstain"
    sure = SuccessCalibration(("wide", "narrow"), ((0.0, 1.0),) * 2, ((0.95, 1.0),) * 2)
    assert isinstance(ActivePlanner(ERRORS, CORR, PRIOR, success=sure).decide(belief, grasps), Grip)
    # The map of the leading profile is the one used: led by "narrow", mapped down, it hands over again.
    mixed = SuccessCalibration(("wide", "narrow"), ((0.0, 1.0),) * 2, ((0.95, 1.0), (0.0, 0.5)))
    led = [("narrow", Belief(2.0, 0.1, (1.0, 0.0, 0.0)))] + grasps[:4]  # precision 10 against 4 x 0.67
    assert type(ActivePlanner(ERRORS, CORR, PRIOR, success=mixed).decide(belief, led)).__name__ == "Abstain"


def test_fitting_on_pairs_of_profiles_is_fitting_alone_for_one_profile_and_names_a_bad_choice(banks):
    one = banks.select(["wide"])
    assert SuccessCalibration.fit(one, sequences="pairs") == SuccessCalibration.fit(one, sequences="alone")
    mixed = SuccessCalibration.fit(banks, sequences="pairs")
    assert mixed.profiles == banks.profiles and mixed != SuccessCalibration.fit(banks)
    with pytest.raises(ValueError, match=r"sequences must be one of \('pairs', 'alone'\), got 'both'"):
        SuccessCalibration.fit(banks, sequences="both")

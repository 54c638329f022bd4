import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from decide import PROB_SUM_TOL, SHAPES, Belief, shape_index

from .strategies import beliefs, probabilities


def test_shape_order_is_the_projects():
    assert SHAPES == ("cylinder", "box", "sphere")
    assert [shape_index(s) for s in SHAPES] == [0, 1, 2]
    with pytest.raises(ValueError, match="unknown shape 'cone'"):
        shape_index("cone")


def test_construction_normalises_types():
    b = Belief(np.float32(12.5), np.int64(4), np.array([0.25, 0.75, 0.0]))
    assert type(b.stiffness_mean) is float and type(b.stiffness_var) is float
    assert b.shape_probs == (0.25, 0.75, 0.0)
    assert all(type(p) is float for p in b.shape_probs)
    assert b.std == 2.0
    assert b.precision == 0.25


def test_frozen_and_hashable():
    b = Belief(10.0, 1.0, (1.0, 0.0, 0.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.stiffness_mean = 3.0
    assert b == Belief(10, 1, [1, 0, 0])
    assert len({b, Belief(10.0, 1.0, (1.0, 0.0, 0.0))}) == 1


def test_from_std():
    b = Belief.from_std(50.0, 3.0, (0.2, 0.3, 0.5))
    assert b.stiffness_var == pytest.approx(9.0)
    with pytest.raises(ValueError, match="stiffness_std"):
        Belief.from_std(50.0, 0.0, (0.2, 0.3, 0.5))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"stiffness_mean": math.nan}, "stiffness_mean must be a finite"),
        ({"stiffness_mean": math.inf}, "stiffness_mean must be a finite"),
        ({"stiffness_mean": "ten"}, "stiffness_mean must be a real number"),
        ({"stiffness_var": 0.0}, "stiffness_var must be a finite number > 0"),
        ({"stiffness_var": -1.0}, "stiffness_var must be a finite number > 0"),
        ({"stiffness_var": math.inf}, "stiffness_var must be a finite number > 0"),
        ({"stiffness_var": math.nan}, "stiffness_var must be a finite number > 0"),
        ({"shape_probs": (0.5, 0.5)}, "must have 3 entries"),
        ({"shape_probs": (0.25, 0.25, 0.25, 0.25)}, "must have 3 entries"),
        ({"shape_probs": (1.2, -0.2, 0.0)}, r"shape_probs\['box'\] must be a finite probability >= 0"),
        ({"shape_probs": (math.nan, 0.5, 0.5)}, r"shape_probs\['cylinder'\]"),
        ({"shape_probs": (0.5, 0.5, 0.1)}, "must sum to 1"),
        ({"shape_probs": "abc"}, "must be 3 numbers"),
        ({"shape_probs": 1.0}, "must be 3 numbers"),
    ],
)
def test_refuses_bad_values(kwargs, fragment):
    args = {"stiffness_mean": 50.0, "stiffness_var": 4.0, "shape_probs": (0.2, 0.3, 0.5)} | kwargs
    with pytest.raises(ValueError, match=fragment):
        Belief(**args)


def test_probability_sum_tolerance():
    off = 3 * PROB_SUM_TOL
    Belief(1.0, 1.0, (0.5, 0.5 - PROB_SUM_TOL / 2, 0.0))
    with pytest.raises(ValueError, match="sum to 1"):
        Belief(1.0, 1.0, (0.5, 0.5 - off, 0.0))
    with pytest.raises(ValueError, match="sum to 1"):
        Belief(1.0, 1.0, (0.5, 0.5 + off, 0.0))


def test_entropy_known_values():
    assert Belief(1.0, 1.0, (1 / 3, 1 / 3, 1 / 3)).entropy == pytest.approx(1.0, abs=1e-12)
    assert Belief(1.0, 1.0, (0.0, 1.0, 0.0)).entropy == 0.0
    # Two equally likely shapes: log 2 / log 3 bits of the three-way choice (eq. 12, base C = 3).
    assert Belief(1.0, 1.0, (0.5, 0.0, 0.5)).entropy == pytest.approx(np.log(2) / np.log(3), rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(probabilities())
def test_entropy_in_unit_interval_and_matches_scipy(probs):
    h = Belief(1.0, 1.0, probs).entropy
    assert 0.0 <= h <= 1.0 + 1e-12
    assert h == pytest.approx(stats.entropy(probs, base=3), abs=1e-12)


def test_most_likely_shape_and_lookup():
    b = Belief(1.0, 1.0, (0.1, 0.3, 0.6))
    assert b.most_likely_shape == "sphere"
    assert b.shape_prob("box") == 0.3
    assert Belief(1.0, 1.0, (0.5, 0.5, 0.0)).most_likely_shape == "cylinder"  # first on a tie


@settings(max_examples=50, deadline=None)
@given(beliefs(), st.floats(0.01, 0.99))
def test_quantile_and_interval_match_scipy(b, q):
    dist = stats.norm(b.stiffness_mean, b.std)
    assert b.quantile(q) == pytest.approx(dist.ppf(q), rel=1e-9, abs=1e-9 * b.std)
    lo, hi = b.interval(0.9)
    assert dist.cdf(hi) - dist.cdf(lo) == pytest.approx(0.9, abs=1e-9)
    assert (lo + hi) / 2 == pytest.approx(b.stiffness_mean, abs=1e-9 * b.std)


@pytest.mark.parametrize("level", [0.0, 1.0, -0.1, 1.5, math.nan, "0.5"])
def test_levels_outside_unit_interval_refused(level):
    b = Belief(1.0, 1.0, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        b.quantile(level)
    with pytest.raises(ValueError):
        b.interval(level)


def test_shift_is_optional_and_normalised():
    assert Belief(1.0, 1.0, (1.0, 0.0, 0.0)).shift is None  # absent: familiar
    b = Belief(1.0, 1.0, (1.0, 0.0, 0.0), np.float32(2.5))
    assert b.shift == 2.5 and type(b.shift) is float
    assert Belief(1.0, 1.0, (1.0, 0.0, 0.0), 0).shift == 0.0 and type(Belief(1.0, 1.0, (1.0, 0, 0), 3).shift) is float
    assert Belief.from_std(50.0, 3.0, (0.2, 0.3, 0.5), shift=1.5).shift == 1.5


@pytest.mark.parametrize("bad", [-0.1, -math.inf, math.nan, math.inf, True, False, "1.0", b"1", [1.0], object()])
def test_refuses_bad_shift_scores(bad):
    with pytest.raises(ValueError, match="shift"):
        Belief(50.0, 4.0, (0.2, 0.3, 0.5), bad)


def test_shift_is_part_of_the_frozen_hashable_value():
    a = Belief(10.0, 1.0, (1.0, 0.0, 0.0), 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.shift = 2.0
    assert a == Belief(10.0, 1.0, (1.0, 0.0, 0.0), 1.0) and hash(a) == hash(Belief(10, 1, [1, 0, 0], 1))
    assert a != Belief(10.0, 1.0, (1.0, 0.0, 0.0)) and a != Belief(10.0, 1.0, (1.0, 0.0, 0.0), 1.5)
    assert len({a, Belief(10.0, 1.0, (1.0, 0.0, 0.0)), Belief(10.0, 1.0, (1.0, 0.0, 0.0), 1.0)}) == 2


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 1e6) | st.integers(0, 10**6))
def test_any_finite_non_negative_score_is_kept_as_a_float(score):
    b = Belief(1.0, 1.0, (0.5, 0.5, 0.0), score)
    assert type(b.shift) is float and b.shift == float(score)

"""Hypothesis strategies shared by the decide tests: beliefs with realistic and odd numbers."""

import math

from hypothesis import strategies as st

from decide import SHAPES, Belief


@st.composite
def probabilities(draw, allow_zero=True):
    """Three shape probabilities on the simplex, sometimes with exact zeros or one-hot."""
    lo = 0.0 if allow_zero else 1e-3
    raw = [draw(st.floats(lo, 1.0)) for _ in SHAPES]
    if sum(raw) == 0.0:
        raw[draw(st.integers(0, len(SHAPES) - 1))] = 1.0
    total = math.fsum(raw)
    return tuple(r / total for r in raw)


@st.composite
def beliefs(draw, mean=(-20.0, 300.0), var=(1e-2, 1e4), allow_zero=True):
    """A valid Belief: mean and variance from the given ranges (variance log-uniform)."""
    m = draw(st.floats(*mean))
    log_v = draw(st.floats(math.log(var[0]), math.log(var[1])))
    return Belief(m, math.exp(log_v), draw(probabilities(allow_zero=allow_zero)))


def belief_lists(min_size=1, max_size=6, **kwargs):
    return st.lists(beliefs(**kwargs), min_size=min_size, max_size=max_size)


@st.composite
def scored_beliefs(draw, **kwargs):
    """A belief from :func:`beliefs` with a shift score, or none (absent), at random."""
    b = draw(beliefs(**kwargs))
    shift = draw(st.none() | st.floats(0.0, 50.0))
    return Belief(b.stiffness_mean, b.stiffness_var, b.shape_probs, shift)

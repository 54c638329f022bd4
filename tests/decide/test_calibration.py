"""Reading calibration: a profile's beliefs corrected against their own reading, fitted on banks."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import Belief, ProbeBank, ReadingCalibration

PRIOR = {"k_mean": 60.0, "k_var": 1800.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}


def _bank(seed: int, soft_factor: float, rel_sd: float, sd_claimed: float, n: int = 400, grasps: int = 3) -> ProbeBank:
    """Log-uniform k in 1..200; below 5 N/m read ``soft_factor`` times too stiff; claimed sd ``sd_claimed`` x mean."""
    rng = np.random.default_rng(seed)
    k = np.exp(rng.uniform(0.0, math.log(200.0), n))
    factor = np.where(k < 5.0, soft_factor, 1.0)[:, None]
    mean = k[:, None] * factor * np.exp(rel_sd * rng.standard_normal((n, grasps)))
    var = (sd_claimed * mean) ** 2
    probs = np.full((n, grasps, 3), 1 / 3)
    seed_arr = np.zeros((n, grasps), dtype=np.uint64)
    meta = {"prior": PRIOR, "profile": "tap", "split": f"synthetic{seed}"}
    return ProbeBank(k, (np.arange(n) % 3).astype(np.int8), mean, var, probs, seed_arr, meta)


@pytest.fixture(scope="module")
def fitted():
    return ReadingCalibration.fit({"tap": _bank(0, 1.8, 0.1, 0.1)})


def test_a_soft_bias_is_taken_out_and_a_calibrated_bank_reads_closer(fitted):
    held = _bank(1, 1.8, 0.1, 0.1)
    out = fitted.bank("tap", held)
    soft = held.stiffness < 4.0
    before = np.abs(np.log(held.mean[soft]) - np.log(held.stiffness[soft, None])).mean()
    after = np.abs(np.log(out.mean[soft]) - np.log(out.stiffness[soft, None])).mean()
    assert before > math.log(1.6) and after < 0.5 * before
    stiff = held.stiffness > 20.0  # read right: left nearly as it is
    np.testing.assert_allclose(out.mean[stiff], held.mean[stiff], rtol=0.1)
    assert out.metadata["reading_calibration"] is True


def test_an_unbiased_but_wide_reading_stays_unbiased_given_k():
    # a posterior correction (E[log k | reading]) would move the lowest readings up: they come
    # from stiffer objects on average. The likelihood's inverse leaves an unbiased profile be.
    fit = ReadingCalibration.fit({"tap": _bank(5, 1.0, 0.6, 0.6, n=2000)})
    held = _bank(6, 1.0, 0.6, 0.6, n=2000)
    out = fit.bank("tap", held)
    for lo, hi in ((1.0, 3.0), (3.0, 10.0), (10.0, 60.0)):
        m = (held.stiffness >= lo) & (held.stiffness < hi)
        err = np.log(out.mean[m]) - np.log(out.stiffness[m, None])
        assert abs(err.mean()) < 0.12, (lo, hi, err.mean())


def test_one_sided_variance_only_widens_and_z2_of_the_calibrated_bank_is_about_one(fitted):
    held = _bank(2, 1.8, 0.2, 0.1)  # claimed 10 %, true scatter 20 %
    out = ReadingCalibration.fit({"tap": _bank(3, 1.8, 0.2, 0.1)}, two_sided=False).bank("tap", held)
    assert np.all(out.var / held.var * (held.mean / out.mean) ** 2 >= 1.0 - 1e-9)
    z2 = ((out.mean - out.stiffness[:, None]) ** 2 / out.var).mean()
    z2_raw = ((held.mean - held.stiffness[:, None]) ** 2 / held.var).mean()
    assert z2_raw > 3.0 and 0.6 < z2 < 1.6


def test_two_sided_narrows_an_over_wide_reading_to_z2_about_one_and_one_sided_leaves_it():
    held = _bank(7, 1.0, 0.1, 0.4)  # claimed 40 %, true scatter 10 %: z^2 about 1/16
    fitting = {"tap": _bank(8, 1.0, 0.1, 0.4)}
    z2 = {}
    for two_sided in (False, True):
        cal = ReadingCalibration.fit(fitting, two_sided=two_sided)
        assert cal.two_sided is two_sided and ReadingCalibration.from_dict(cal.to_dict()) == cal
        out = cal.bank("tap", held)
        z2[two_sided] = ((out.mean - out.stiffness[:, None]) ** 2 / out.var).mean()
    assert z2[False] < 0.15 and 0.6 < z2[True] < 1.6


def test_a_belief_is_calibrated_as_its_bank_grasp(fitted):
    held = _bank(4, 1.8, 0.1, 0.1, n=20)
    out = fitted.bank("tap", held)
    for i in range(0, 20, 5):
        b = fitted.belief("tap", held.belief(i, 1))
        assert b.stiffness_mean == pytest.approx(out.mean[i, 1], rel=1e-12)
        assert b.stiffness_var == pytest.approx(out.var[i, 1], rel=1e-12)
        assert b.shape_probs == held.belief(i, 1).shape_probs


@settings(max_examples=60, deadline=None)
@given(a=st.floats(-5.0, 400.0), b=st.floats(-5.0, 400.0))
def test_calibrated_readings_keep_their_order(fitted, a, b):
    lo, hi = sorted((a, b))
    if lo == 0.0 or hi == 0.0:
        return
    cal_lo = fitted.belief("tap", Belief(lo, 4.0, (1 / 3, 1 / 3, 1 / 3))).stiffness_mean
    cal_hi = fitted.belief("tap", Belief(hi, 4.0, (1 / 3, 1 / 3, 1 / 3))).stiffness_mean
    assert cal_lo <= cal_hi + 1e-9 and math.isfinite(cal_lo) and math.isfinite(cal_hi)


def test_round_trip_and_bad_input(fitted):
    again = ReadingCalibration.from_dict(fitted.to_dict())
    assert again.to_dict() == fitted.to_dict()
    with pytest.raises(ValueError, match="no profile 'stair'"):
        fitted.belief("stair", Belief(3.0, 1.0, (1 / 3, 1 / 3, 1 / 3)))
    off_scale = _bank(0, 1.0, 0.1, 0.1, n=5)
    with pytest.raises(ValueError, match="grasps of mean > 0"):
        ReadingCalibration.fit({"tap": replace(off_scale, mean=-off_scale.mean)})
    with pytest.raises(ValueError, match="bins=0"):
        ReadingCalibration.fit({"tap": _bank(0, 1.0, 0.1, 0.1)}, bins=0)
    bad = fitted.to_dict() | {"two_sided": False}
    bad["var_log_scale"][0][0] = -0.5
    with pytest.raises(ValueError, match="one-sided variance scale must be >= 1"):
        ReadingCalibration.from_dict(bad)
    assert ReadingCalibration.from_dict(bad | {"two_sided": True}).two_sided  # a narrowing scale is its to hold
    with pytest.raises(ValueError, match="two_sided must be a bool"):
        ReadingCalibration.from_dict(fitted.to_dict() | {"two_sided": "yes"})
    with pytest.raises(ValueError, match="optionally \\['two_sided', 'var_exponent'\\]"):
        ReadingCalibration.from_dict(fitted.to_dict() | {"widen": True})
    one_sided = ReadingCalibration.fit({"tap": _bank(0, 1.8, 0.1, 0.1)}, two_sided=False)
    legacy = {k: v for k, v in one_sided.to_dict().items() if k != "two_sided"}  # written before two_sided
    assert ReadingCalibration.from_dict(legacy) == one_sided
    bad = fitted.to_dict()
    bad["log_k"][0] = bad["log_k"][0][::-1]
    with pytest.raises(ValueError, match="strictly increasing"):
        ReadingCalibration.from_dict(bad)
    with pytest.raises(ValueError, match="expected a mapping"):
        ReadingCalibration.from_dict({"profiles": ["tap"]})


def test_concatenated_banks_hold_every_object_and_refuse_another_estimator():
    a, b = _bank(0, 1.0, 0.1, 0.1, n=30), _bank(1, 1.0, 0.1, 0.1, n=12)
    both = ProbeBank.concatenate([a, b])
    assert both.n_objects == 42 and both.metadata["objects"] == 42
    assert both.metadata["split"] == "synthetic0+synthetic1"
    np.testing.assert_array_equal(both.mean[30:], b.mean)
    np.testing.assert_array_equal(both.objects([31, 0]).stiffness, [b.stiffness[1], a.stiffness[0]])
    with pytest.raises(ValueError, match="profile"):
        ProbeBank.concatenate([a, b.with_metadata(profile="stair")])
    with pytest.raises(ValueError, match="grasps per object"):
        ProbeBank.concatenate([a, _bank(2, 1.0, 0.1, 0.1, n=5, grasps=2)])
    with pytest.raises(IndexError, match="object indices"):
        a.objects([30])


def test_on_the_shipped_validation_banks_held_out_two_sided_reads_closer_to_its_error_than_one_sided():
    # fitted on val_log and half of val_dense's stiffnesses, read on the other half's grasps
    from decide.env import BANKS_DIR
    from decide.profile_sources import bank_profile

    models = ("standard", "stair", "quickstair", "tap")
    val_log = {m: ProbeBank.load(BANKS_DIR / f"val_log_{m}.npz") for m in models}
    dense = {m: ProbeBank.load(BANKS_DIR / f"val_dense_{m}.npz") for m in models}
    rank = np.searchsorted(np.unique(dense["standard"].stiffness), dense["standard"].stiffness)
    fit_part, held_part = np.flatnonzero(rank % 2 == 1), np.flatnonzero(rank % 2 == 0)
    raw = {bank_profile(val_log[m]): ProbeBank.concatenate([val_log[m], dense[m].objects(fit_part)]) for m in models}
    nll = {}
    for two_sided in (False, True):
        cal = ReadingCalibration.fit(raw, two_sided=two_sided)
        for m in models:
            held = cal.bank(bank_profile(dense[m]), dense[m].objects(held_part))
            z2 = (held.mean - held.stiffness[:, None]) ** 2 / held.var
            nll[two_sided, m] = float(np.mean(0.5 * np.log(2 * np.pi * held.var) + 0.5 * z2))
            if two_sided:
                assert 0.8 < z2.mean() < 1.2, (m, z2.mean())
    assert all(nll[True, m] <= nll[False, m] for m in models), nll
    assert nll[True, "stair"] < nll[False, "stair"] - 0.05  # the widest soft beliefs gain the most


def _anti_informative_bank(seed: int, n: int = 600) -> ProbeBank:
    """Errors of 15 % whatever the estimator claims; the claimed sd is drawn from 5 % to 80 % at random."""
    bank = _bank(seed, 1.0, 0.15, 0.1, n=n)
    rng = np.random.default_rng(seed + 100)
    return replace(bank, var=(bank.mean * np.exp(rng.uniform(math.log(0.05), math.log(0.8), bank.mean.shape))) ** 2)


def test_where_the_reported_spread_says_nothing_the_reading_sets_the_variance_and_held_out_nll_drops():
    fitting, held = {"tap": _anti_informative_bank(11)}, _anti_informative_bank(12)
    shared = ReadingCalibration.fit(fitting)
    scaled = ReadingCalibration.fit(fitting, exponents=(1.0,))
    assert max(shared.var_exponent[0]) <= 0.25 and set(scaled.var_exponent[0]) == {1.0}

    def nll(cal: ReadingCalibration) -> float:
        out = cal.bank("tap", held)
        z2 = (out.mean - out.stiffness[:, None]) ** 2 / out.var
        return float(np.mean(0.5 * np.log(2 * math.pi * out.var) + 0.5 * z2))

    assert nll(shared) < nll(scaled) - 0.2
    again = ReadingCalibration.from_dict(shared.to_dict())
    assert again == shared and again.var_exponent == shared.var_exponent
    out = shared.bank("tap", held)  # one grasp's plain-float path gives its bank's variance
    for i in range(0, held.n_objects, 7):
        for j in range(held.mean.shape[1]):
            var = shared.belief("tap", held.belief(i, j)).stiffness_var
            np.testing.assert_allclose(var, out.var[i, j], rtol=1e-12)


def test_variance_shares_are_checked():
    fitting = {"tap": _anti_informative_bank(11, n=60)}
    with pytest.raises(ValueError, match="exponents must be shares in \\[0, 1\\]"):
        ReadingCalibration.fit(fitting, exponents=(0.5, 1.5))
    with pytest.raises(ValueError, match="one-sided calibration keeps the reported variance"):
        ReadingCalibration.fit(fitting, two_sided=False, exponents=(0.5, 1.0))
    data = ReadingCalibration.fit(fitting).to_dict()
    bad = data | {"var_exponent": [[2.0] * len(data["var_knots"][0])]}
    with pytest.raises(ValueError, match="one share in \\[0, 1\\] per variance knot"):
        ReadingCalibration.from_dict(bad)
    with pytest.raises(ValueError, match="one share in \\[0, 1\\] per variance knot"):
        ReadingCalibration.from_dict(data | {"var_exponent": [[0.5]]})
    one_sided = ReadingCalibration.fit(fitting, two_sided=False).to_dict()
    with pytest.raises(ValueError, match="keeps the reported variance \\(b = 1\\)"):
        ReadingCalibration.from_dict(one_sided | {"var_exponent": [[0.0] * len(one_sided["var_knots"][0])]})


@settings(max_examples=60, deadline=None)
@given(mean=st.floats(-5.0, 1e4), var=st.floats(1e-8, 1e8))
def test_a_calibrated_variance_is_finite_and_positive_for_any_reading(mean, var):
    cal = ReadingCalibration.fit({"tap": _anti_informative_bank(11, n=60)})
    out = cal.belief("tap", Belief(mean, var, (1 / 3, 1 / 3, 1 / 3)))
    assert math.isfinite(out.stiffness_var) and out.stiffness_var > 0.0


# --- per profile and shape ---------------------------------------------------------------------------


def _shaped_bank(seed: int, factors: tuple[float, ...], n: int = 600, grasps: int = 3, named=None) -> ProbeBank:
    """Soft objects (k < 5) read ``factors[shape]`` too stiff; the grasps name ``named``, or the true shape."""
    rng = np.random.default_rng(seed)
    k = np.exp(rng.uniform(0.0, math.log(200.0), n))
    shape = (np.arange(n) % 3).astype(np.int8)
    factor = np.where(k < 5.0, np.array(factors)[shape], 1.0)[:, None]
    mean = k[:, None] * factor * np.exp(0.1 * rng.standard_normal((n, grasps)))
    probs = np.full((n, grasps, 3), 0.05)
    read = shape if named is None else np.full(n, named)
    probs[np.arange(n), :, read] = 0.9
    meta = {"prior": PRIOR, "profile": "tap", "split": f"synthetic{seed}"}
    return ProbeBank(k, shape, mean, (0.1 * mean) ** 2, probs, np.zeros((n, grasps), dtype=np.uint64), meta)


def _soft_error(bank: ProbeBank, shape: int) -> float:
    m = (bank.stiffness < 4.0) & (bank.shape == shape)
    return float(np.abs(np.log(bank.mean[m]) - np.log(bank.stiffness[m, None])).mean())


def test_per_shape_a_bias_of_each_shape_is_taken_out_where_one_curve_leaves_it():
    from decide import ShapeReadingCalibration

    factors = (1.8, 1.0, 0.6)  # cylinders read too stiff, boxes right, spheres too soft
    fit, held = _shaped_bank(0, factors), _shaped_bank(1, factors)
    pooled = ReadingCalibration.fit({"tap": fit}).bank("tap", held)
    by_shape = ShapeReadingCalibration.fit({"tap": fit}).bank("tap", held)
    for s in (0, 2):
        assert _soft_error(by_shape, s) < 0.5 * _soft_error(pooled, s)
        assert _soft_error(by_shape, s) < 0.15
    assert by_shape.metadata["reading_calibration_by_shape"] is True


def test_per_shape_a_grasp_takes_the_rows_of_the_shape_it_names():
    from decide import SHAPE_KEY, ShapeReadingCalibration

    cal = ShapeReadingCalibration.fit({"tap": _shaped_bank(0, (1.8, 1.0, 0.6))})
    # every grasp named a sphere: each is calibrated by the sphere rows, whatever its true shape
    held = _shaped_bank(1, (1.8, 1.0, 0.6), named=2)
    out = cal.bank("tap", held)
    want = cal.rows.bank(SHAPE_KEY.format(profile="tap", shape="sphere"), held)
    np.testing.assert_array_equal(out.mean, want.mean)
    np.testing.assert_array_equal(out.var, want.var)
    i, j = 7, 1
    b = held.belief(i, j)
    assert cal.belief("tap", b) == Belief(out.mean[i, j], out.var[i, j], b.shape_probs, b.shift)


def test_per_shape_round_trip_and_bad_input():
    from decide import ShapeReadingCalibration

    bank = _shaped_bank(0, (1.8, 1.0, 0.6))
    cal = ShapeReadingCalibration.fit({"tap": bank})
    assert cal.profiles == ("tap",)
    assert ShapeReadingCalibration.from_dict(cal.to_dict()) == cal
    with pytest.raises(ValueError, match="no profile 'stair'"):
        cal.belief("stair", Belief(3.0, 1.0, (1.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="holds no sphere objects"):
        ShapeReadingCalibration.fit({"tap": bank.objects(np.flatnonzero(bank.shape != 2))})
    with pytest.raises(ValueError, match="missing \\['tap\\|sphere'\\]"):
        ShapeReadingCalibration(ReadingCalibration.fit({"tap|cylinder": bank, "tap|box": bank}))
    with pytest.raises(ValueError, match="not named 'profile\\|shape'"):
        ShapeReadingCalibration(ReadingCalibration.fit({"tap": bank}))
    with pytest.raises(ValueError, match="by_shape"):
        ShapeReadingCalibration.from_dict(ReadingCalibration.fit({"tap": bank}).to_dict())

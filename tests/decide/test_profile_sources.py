"""ProfileBanks (one bank per probe profile of the same objects) and ProfileCorrelation.subset."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decide import DEFAULT_PROFILE, SHAPES, Belief, ProbeBank, ProfileBanks, ProfileCorrelation
from decide.profile_sources import bank_profile

PRIOR = {"k_mean": 99.0, "k_var": 3332.0, "shape_probs": [1 / 3, 1 / 3, 1 / 3]}
CORR = ProfileCorrelation(("table1", "stair", "tap"), ((0.3, 0.1, 0.05), (0.1, 0.4, 0.0), (0.05, 0.0, 0.2)))


def objects(n=12, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(5.0, 195.0, n), rng.integers(0, len(SHAPES), n)


def profile_bank(k, shape, profile=None, *, probes=4, rho=0.3, rel_sd=0.25, prior=PRIOR, seed=0) -> ProbeBank:
    """A small random bank of the objects (k, shape); ``profile`` None records none (Table 1's)."""
    rng = np.random.default_rng(seed)
    n = len(k)
    sd = rel_sd * k[:, None] * np.exp(0.1 * rng.normal(size=(n, probes)))
    z = np.sqrt(rho) * rng.normal(size=(n, 1)) + np.sqrt(1 - rho) * rng.normal(size=(n, probes))
    probs = rng.dirichlet(np.ones(len(SHAPES)), size=(n, probes))
    meta = {"rho": rho, "probes": probes}
    if prior is not None:
        meta["prior"] = prior
    if profile is not None:
        meta["profile"] = profile
    seeds = np.arange(n * probes, dtype=np.uint64).reshape(n, probes)
    return ProbeBank(k, shape.astype(np.int8), k[:, None] + sd * z, sd**2, probs, seeds, meta)


@pytest.fixture(scope="module")
def banks():
    k, shape = objects()
    return {
        "table1": profile_bank(k, shape, None, seed=1),
        "stair": profile_bank(k, shape, "stair", rho=0.4, seed=2),
        "tap": profile_bank(k, shape, "tap", probes=3, rho=0.2, seed=3),
    }


def test_profiles_are_read_from_the_banks_metadata(banks):
    assert bank_profile(banks["table1"]) == DEFAULT_PROFILE == "table1"
    assert bank_profile(banks["stair"]) == "stair"
    src = ProfileBanks([banks["stair"], banks["table1"]], correlation=CORR)
    assert src.profiles == ("stair", "table1")  # in the order given
    assert src.bank("table1") is banks["table1"] and src.bank("stair") is banks["stair"]
    for bad in (3, "", None):
        with pytest.raises(ValueError, match="metadata 'profile'"):
            bank_profile(banks["stair"].with_metadata(profile=bad))


def test_one_bank_fuses_with_its_own_rho_and_paths_load(banks, tmp_path):
    src = ProfileBanks([banks["stair"]])
    assert src.profiles == ("stair",)
    assert src.correlation == ProfileCorrelation.single("stair", 0.4)
    assert src.duration("stair") is None
    paths = [banks["table1"].save(tmp_path / "a.npz"), str(banks["tap"].save(tmp_path / "b.json"))]
    loaded = ProfileBanks(paths, correlation=CORR)
    assert loaded.profiles == ("table1", "tap")
    assert loaded.probe(3, "tap", 2) == banks["tap"].belief(3, 2)


def test_truth_prior_and_size_come_from_the_common_objects(banks):
    src = ProfileBanks(list(banks.values()), correlation=CORR)
    bank = banks["table1"]
    assert src.n_objects == bank.n_objects == 12
    assert src.prior == bank.prior == Belief(99.0, 3332.0, (1 / 3, 1 / 3, 1 / 3))
    for i in range(src.n_objects):
        truth = src.truth(i)
        assert truth.stiffness == bank.stiffness[i] and truth.shape == SHAPES[bank.shape[i]]
    with pytest.raises(IndexError, match="object 12 out of range"):
        src.truth(12)
    assert "tap" in repr(src)


def test_refuses_no_banks():
    with pytest.raises(ValueError, match="at least one bank"):
        ProfileBanks([])


def test_refuses_two_banks_of_one_profile(banks):
    twin = banks["table1"].with_metadata(profile="table1")  # named explicitly: still the default's profile
    with pytest.raises(ValueError, match="two banks of profile 'table1'"):
        ProfileBanks([banks["table1"], twin], correlation=CORR)
    with pytest.raises(ValueError, match="two banks of profile 'stair'"):
        ProfileBanks([banks["stair"], banks["stair"]], correlation=CORR)


@pytest.mark.parametrize("what", ["stiffness", "shape", "count"])
def test_refuses_banks_of_different_objects(banks, what):
    k, shape = objects()
    if what == "stiffness":
        k = k.copy()
        k[5] *= 1.01
    elif what == "shape":
        shape = shape.copy()
        shape[5] = (shape[5] + 1) % len(SHAPES)
    else:
        k, shape = k[:-1], shape[:-1]
    other = profile_bank(k, shape, "stair", seed=2)
    with pytest.raises(ValueError, match="'table1' and 'stair' hold different objects"):
        ProfileBanks([banks["table1"], other], correlation=CORR)


@pytest.mark.parametrize(
    ("prior", "match"),
    [
        ({**PRIOR, "k_mean": 100.0}, "different training priors"),
        ({**PRIOR, "k_var": 3000.0}, "different training priors"),
        ({**PRIOR, "shape_probs": [0.5, 0.25, 0.25]}, "different training priors"),
        (None, "one records a training prior, one not"),
    ],
)
def test_refuses_banks_of_different_priors(banks, prior, match):
    k, shape = objects()
    other = profile_bank(k, shape, "stair", prior=prior, seed=2)
    with pytest.raises(ValueError, match=match):
        ProfileBanks([banks["table1"], other], correlation=CORR)
    # A prior equal within rounding is the same prior.
    close = profile_bank(k, shape, "stair", prior={**PRIOR, "k_var": 3332.0 * (1 + 1e-12)}, seed=2)
    assert ProfileBanks([banks["table1"], close], correlation=CORR).prior == banks["table1"].prior


def test_refuses_a_correlation_that_lacks_a_profile(banks):
    corr = CORR.subset(["table1", "tap"])
    with pytest.raises(ValueError, match="unknown profile 'stair'"):
        ProfileBanks([banks["table1"], banks["stair"]], correlation=corr)
    with pytest.raises(ValueError, match="unknown profile 'stair'"):
        ProfileBanks([banks["stair"]], correlation=ProfileCorrelation.single("table1", 0.3))


def test_refuses_two_profiles_without_a_correlation(banks):
    with pytest.raises(ValueError, match=r"\['table1', 'stair'\] need a correlation"):
        ProfileBanks([banks["table1"], banks["stair"]])


@pytest.mark.parametrize(
    ("durations", "match"),
    [
        ({"table1": 2.2}, "durations lack profile 'stair'"),
        ({"table1": 2.2, "stair": 0.0}, "'stair' must be a finite number of seconds > 0"),
        ({"table1": 2.2, "stair": -1.0}, "'stair' must be a finite number"),
        ({"table1": math.nan, "stair": 2.2}, "'table1' must be a finite number"),
        ({"table1": 2.2, "stair": math.inf}, "'stair' must be a finite number"),
        ({"table1": True, "stair": 2.2}, "'table1' must be a finite number"),
        ({"table1": 2.2, "stair": "4.4"}, "'stair' must be a finite number"),
    ],
)
def test_refuses_bad_durations(banks, durations, match):
    with pytest.raises(ValueError, match=match):
        ProfileBanks([banks["table1"], banks["stair"]], correlation=CORR, durations=durations)


def test_durations_are_kept_per_profile(banks):
    src = ProfileBanks([banks["table1"], banks["stair"]], correlation=CORR, durations={"table1": 2.2, "stair": 4})
    assert src.duration("table1") == 2.2 and src.duration("stair") == 4.0
    with pytest.raises(ValueError, match="no bank of profile 'tap'"):
        src.duration("tap")


@settings(max_examples=30, deadline=None)
@given(obj=st.integers(0, 11), grasp=st.integers(0, 2), profile=st.sampled_from(["table1", "stair", "tap"]))
def test_a_probe_is_that_profiles_banks_belief(banks, obj, grasp, profile):
    src = ProfileBanks(list(banks.values()), correlation=CORR)
    assert src.probe(obj, profile, grasp) == banks[profile].belief(obj, grasp)


def test_a_profile_without_a_bank_is_named_with_the_profiles_held(banks):
    src = ProfileBanks([banks["table1"], banks["stair"]], correlation=CORR)
    with pytest.raises(ValueError, match=r"no bank of profile 'tap': these banks hold \['table1', 'stair'\]"):
        src.probe(0, "tap", 0)
    with pytest.raises(ValueError, match=r"'tap'.*\['table1', 'stair'\]"):
        src.bank("tap")


def test_max_probes_is_the_fewest_any_bank_holds(banks):
    assert ProfileBanks([banks["table1"], banks["stair"]], correlation=CORR).max_probes == 4
    assert ProfileBanks(list(banks.values()), correlation=CORR).max_probes == 3
    with pytest.raises(IndexError, match="probe 3 out of range"):
        ProfileBanks(list(banks.values()), correlation=CORR).probe(0, "tap", 3)


def test_the_correlation_is_the_block_of_the_banks_profiles(banks):
    src = ProfileBanks([banks["tap"], banks["table1"]], correlation=CORR)
    assert src.correlation.profiles == ("tap", "table1")
    assert src.correlation.matrix == ((0.2, 0.05), (0.05, 0.3))


def test_select_keeps_the_correlation_block_and_durations(banks):
    durations = {"table1": 2.2, "stair": 4.4, "tap": 1.1}
    src = ProfileBanks(list(banks.values()), correlation=CORR, durations=durations)
    sub = src.select(["tap", "stair"])
    assert sub.profiles == ("tap", "stair")
    assert sub.correlation == CORR.subset(["tap", "stair"])
    for p in sub.profiles:
        for q in sub.profiles:
            assert sub.correlation.rho(p, q) == src.correlation.rho(p, q)
        assert sub.duration(p) == durations[p] and sub.bank(p) is banks[p]
    assert sub.max_probes == 3 and sub.prior == src.prior and sub.n_objects == src.n_objects
    one = src.select(["stair"])
    assert one.correlation == ProfileCorrelation.single("stair", 0.4) and one.max_probes == 4
    no_durations = ProfileBanks(list(banks.values()), correlation=CORR).select(["table1"])
    assert no_durations.duration("table1") is None
    with pytest.raises(ValueError, match="no bank of profile 'slide'"):
        src.select(["table1", "slide"])


@st.composite
def correlations(draw):
    """A random valid correlation: C = A A^T (PSD), scaled so its largest diagonal entry is below 1."""
    n = draw(st.integers(1, 5))
    m = draw(st.integers(1, 5))
    a = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=n * m, max_size=n * m))).reshape(n, m)
    c = a @ a.T
    c = 0.5 * (c + c.T)  # exactly symmetric
    top = float(np.diag(c).max())
    if top > 1e-12:  # a tinier (subnormal) diagonal would overflow the scale
        c = c * (draw(st.floats(0.05, 0.95)) / top)
    else:
        c = np.zeros_like(c)
    names = tuple(f"p{i}" for i in range(n))
    return ProfileCorrelation(names, tuple(tuple(float(v) for v in row) for row in c))


@settings(max_examples=60, deadline=None)
@given(corr=correlations(), data=st.data())
def test_subset_reorders_rows_and_columns_together(corr, data):
    order = data.draw(st.permutations(corr.profiles))
    keep = order[: data.draw(st.integers(1, len(order)))]
    sub = corr.subset(keep)
    assert sub.profiles == tuple(keep)
    for i, p in enumerate(keep):
        for j, q in enumerate(keep):
            assert sub.matrix[i][j] == corr.rho(p, q) == sub.rho(p, q)
    assert corr.subset(corr.profiles) == corr
    assert sub.subset(sorted(keep)) == corr.subset(sorted(keep))  # a subset of a subset is the block


def test_subset_refuses_unknown_duplicate_or_no_profiles():
    with pytest.raises(ValueError, match="unknown profile 'slide'"):
        CORR.subset(["table1", "slide"])
    with pytest.raises(ValueError, match="distinct"):
        CORR.subset(["table1", "table1"])
    with pytest.raises(ValueError, match="distinct non-empty"):
        CORR.subset([])


def test_numpy_durations_are_accepted(banks):
    src = ProfileBanks([banks["table1"]], durations={"table1": np.float32(4.4)})
    assert src.duration("table1") == pytest.approx(4.4)


def test_a_string_is_not_a_list_of_profiles():
    with pytest.raises(ValueError, match="sequence of names"):
        ProfileCorrelation("ab", ((0.1, 0.0), (0.0, 0.1)))

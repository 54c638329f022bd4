"""Damaged probe banks: ProbeBank.load raises BankError naming the file, never numpy's, zipfile's or json's error."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import decide
from decide import BankSource, ProbeBank
from decide.bank import BankError
from tests.damage import npz_damage
from tests.decide.banks import synthetic_bank

BANK = synthetic_bank(n=4, probes=3, seed=1)


@pytest.fixture(scope="module")
def valid_npz(tmp_path_factory):
    return BANK.save(tmp_path_factory.mktemp("bank") / "bank.npz").read_bytes()


@pytest.fixture(scope="module")
def valid_doc(tmp_path_factory):
    return json.loads(BANK.save(tmp_path_factory.mktemp("bank") / "bank.json").read_text())


@pytest.mark.parametrize("kind", sorted(npz_damage(b"x" * 200)))
def test_a_damaged_npz_bank_is_a_bank_error(kind, valid_npz, tmp_path):
    path = tmp_path / "bank.npz"
    path.write_bytes(npz_damage(valid_npz)[kind])
    with pytest.raises(BankError) as info:
        ProbeBank.load(path)
    assert str(path) in str(info.value) and info.value.path == path


def _arrays(**changes):
    arrays = {
        "stiffness": BANK.stiffness,
        "shape": BANK.shape,
        "mean": BANK.mean,
        "var": BANK.var,
        "probs": BANK.probs,
        "seed": BANK.seed,
        "metadata": np.array(json.dumps({**BANK.metadata, "schema_version": 2, "shapes": list(decide.SHAPES)})),
    }
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    return arrays


def _meta(**changes):
    meta = {**BANK.metadata, "schema_version": 2, "shapes": list(decide.SHAPES)} | changes
    return np.array(json.dumps(meta))


NPZ_SCHEMA = {
    "1-D mean": ({"mean": BANK.mean[:, 0]}, r"'mean' must have shape \(objects, grasps\), got \(4,\)"),
    "3-D mean": ({"mean": BANK.mean[..., None]}, "'mean' must have shape"),
    "mean of strings": ({"mean": BANK.mean.astype(str)}, "'mean' must hold numbers"),
    "shape of floats": ({"shape": BANK.shape.astype(float)}, "'shape' must hold integers"),
    "no seed": ({"seed": None}, r"missing bank arrays \['seed'\]"),
    "metadata not JSON": ({"metadata": np.array("{")}, "'metadata' must be JSON"),
    "metadata a list": ({"metadata": np.array("[]")}, "must be a JSON object, found a JSON list"),
    "metadata numbers": ({"metadata": np.zeros(2)}, "'metadata' must be a JSON string"),
    "rho 2": ({"metadata": _meta(rho=2.0)}, r"stored rho must be a number in \[0, 1\) .*found 2.0"),
    "rho -0.1": ({"metadata": _meta(rho=-0.1)}, "found -0.1"),
    "rho a string": ({"metadata": _meta(rho="0.3")}, "found '0.3'"),
    "rho true": ({"metadata": _meta(rho=True)}, "found True"),
    "prior without k_var": ({"metadata": _meta(prior={"k_mean": 1.0, "shape_probs": [1, 0, 0]})}, "stored prior"),
    "shapes reordered": ({"metadata": _meta(shapes=["box", "cylinder", "sphere"])}, "shape order"),
    "schema 3": ({"metadata": _meta(schema_version=3)}, "bank schema 3"),
    "negative variance": ({"var": -BANK.var}, "variances must be > 0"),
}


@pytest.mark.parametrize("kind", sorted(NPZ_SCHEMA))
def test_an_npz_bank_of_another_schema_names_the_value(kind, tmp_path):
    changes, fragment = NPZ_SCHEMA[kind]
    path = tmp_path / "bank.npz"
    np.savez(path, **_arrays(**changes))
    with pytest.raises(BankError, match=fragment) as info:
        ProbeBank.load(path)
    assert str(path) in str(info.value)


JSON_DAMAGE = {
    "empty": ("", "found an empty file"),
    "invalid": ("{", "found invalid JSON"),
    "a list": ("[1]", "found a JSON list"),
    "no metadata": ('{"mean": [[1.0]]}', "no 'metadata' object"),
    "binary": (None, "expected a JSON probe bank"),
    "deeply nested": ("[" * 100_000, "found invalid JSON"),
}


@pytest.mark.parametrize("kind", sorted(JSON_DAMAGE))
def test_a_damaged_json_bank_is_a_bank_error(kind, tmp_path):
    text, fragment = JSON_DAMAGE[kind]
    path = tmp_path / "bank.json"
    if text is None:
        path.write_bytes(bytes(range(128, 256)))
    else:
        path.write_text(text)
    with pytest.raises(BankError, match=fragment) as info:
        ProbeBank.load(path)
    assert str(path) in str(info.value)


def _set(doc, name, value):
    doc = json.loads(json.dumps(doc))
    if name.startswith("metadata."):
        doc["metadata"][name.split(".", 1)[1]] = value
    else:
        doc[name] = value
    return doc


JSON_SCHEMA = {
    "seed -1": ("seed", "first=-1", r"'seed' values must be integers in 0 \.\. 2\^64 - 1, found -1"),
    "seed 2^64": ("seed", "first=18446744073709551616", "found 18446744073709551616"),
    "seed 1.5": ("seed", "first=1.5", "'seed' must be a \\(nested\\) list of integers"),
    "shape 7": ("shape", "first=7", "'shape' values must be indices"),
    "mean of strings": ("mean", 'first="a"', "'mean' must be a \\(nested\\) list of numbers"),
    "mean with true": ("mean", "first=true", "list of numbers"),
    "mean ragged": ("mean", [[1.0, 2.0], [3.0]], "'mean' must be a rectangular array"),
    "mean 1-D": ("mean", [1.0, 2.0, 3.0, 4.0], r"'mean' must have shape \(objects, grasps\)"),
    "mean an object": ("mean", {"a": 1}, "list of numbers"),
    "var NaN": ("var", "first=NaN", "'var' holds non-finite values"),
    "stiffness huge integer": ("stiffness", "first=" + "9" * 400, "invalid JSON|rectangular|non-finite"),
    "rho 1": ("metadata.rho", 1.0, r"stored rho must be a number in \[0, 1\)"),
    "rho null is 0": ("metadata.rho", None, None),
}


def _first(value, new):
    """``value`` (a nested list) with its first scalar replaced by ``new``."""
    if isinstance(value, list):
        return [_first(value[0], new), *value[1:]]
    return new


@pytest.mark.parametrize("kind", sorted(JSON_SCHEMA))
def test_a_json_bank_of_another_schema_names_the_value(kind, valid_doc, tmp_path):
    name, value, fragment = JSON_SCHEMA[kind]
    path = tmp_path / "bank.json"
    if isinstance(value, str) and value.startswith("first="):
        doc = _set(valid_doc, name, _first(valid_doc[name], "@@"))
        path.write_text(json.dumps(doc).replace('"@@"', value.removeprefix("first=")))
    else:
        path.write_text(json.dumps(_set(valid_doc, name, value)))
    if fragment is None:
        assert ProbeBank.load(path).rho == 0.0
        return
    with pytest.raises(BankError, match=fragment) as info:
        ProbeBank.load(path)
    assert str(path) in str(info.value)


def test_a_source_names_the_banks_own_rho_not_the_argument():
    with pytest.raises(ValueError, match=r"the bank's stored rho must be in \[0, 1\), got 1.5"):
        BankSource(BANK.with_metadata(rho=1.5))
    with pytest.raises(ValueError, match=r"rho must be in \[0, 1\), got 2.0"):
        BankSource(BANK, rho=2)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=600))
def test_random_bytes_are_never_read_as_a_bank(data, tmp_path):
    for name in ("fuzz.npz", "fuzz.json"):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(BankError, match=name):
            ProbeBank.load(tmp_path / name)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(at=st.integers(0, 10**6), value=st.integers(0, 255))
def test_a_changed_byte_in_an_npz_bank_loads_or_is_a_bank_error(at, value, valid_npz, tmp_path):
    data = bytearray(valid_npz)
    data[at % len(data)] = value
    (tmp_path / "mutated.npz").write_bytes(bytes(data))
    try:
        bank = ProbeBank.load(tmp_path / "mutated.npz")
    except BankError as err:
        assert "mutated.npz" in str(err)
    else:
        assert bank.mean.shape == (4, 3)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    name=st.sampled_from(["stiffness", "shape", "mean", "var", "probs", "seed", "shift", "metadata"]), value=JSON_VALUES
)
def test_any_json_value_in_a_bank_loads_or_is_a_bank_error(name, value, valid_doc, tmp_path):
    path = tmp_path / "fuzz.json"
    path.write_text(json.dumps(_set(valid_doc, name, value)))
    try:
        ProbeBank.load(path)
    except BankError as err:
        assert "fuzz.json" in str(err)


# --- the environments stop at the end of an episode -----------------------------------------


@pytest.mark.parametrize("env_id", [decide.ENV_ID, decide.ENV_ID_V1])
def test_both_environments_refuse_a_step_after_the_end_until_reset(env_id):
    env = gym.make(env_id, source=BankSource(BANK))
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(1)
    assert terminated and not truncated
    for action in (0, 1):  # neither a re-probe nor another grip pays again
        with pytest.raises(RuntimeError, match="terminated .* call reset"):
            env.step(action)
    env.reset(seed=1)
    for _ in range(BANK.probes - 1):
        assert env.step(0)[2] is False
    assert env.step(0)[2] is True  # at max_probes a re-probe grips: the episode ends, it is not truncated
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)

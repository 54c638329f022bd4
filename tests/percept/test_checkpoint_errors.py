"""Damaged checkpoints: load_checkpoint raises CheckpointError naming the file, never torch's or json's error."""

import json
import shutil

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from percept.checkpoint import CONFIG, WEIGHTS, CheckpointError, load_checkpoint, save_checkpoint
from percept.model import Estimator, EstimatorConfig
from tests.damage import Payload, byte_damage

TINY = EstimatorConfig(hidden=4)


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    folder = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", Estimator(TINY), {"note": "tiny"})
    load_checkpoint(folder)
    return folder


def _copy(valid, tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(valid, folder)
    return folder


def _config(valid) -> dict:
    return json.loads((valid / CONFIG).read_text())


def _torch_bytes(obj, tmp_path) -> bytes:
    torch.save(obj, tmp_path / "obj.pt")
    return (tmp_path / "obj.pt").read_bytes()


@pytest.mark.parametrize("kind", sorted(byte_damage(b"x" * 200)))
def test_damaged_weights_are_a_checkpoint_error(kind, valid, tmp_path, capsys):
    folder = _copy(valid, tmp_path)
    (folder / WEIGHTS).write_bytes(byte_damage((valid / WEIGHTS).read_bytes())[kind])
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(folder)
    assert str(folder / WEIGHTS) in str(info.value) and "weights_only=False" not in str(info.value)
    assert "PAYLOAD RAN" not in capsys.readouterr().out


WEIGHTS_DAMAGE = {
    "a torch pickle payload": lambda tmp: _torch_bytes({"w": Payload()}, tmp),
    "a list of tensors": lambda tmp: _torch_bytes([torch.zeros(2)], tmp),
    "a dict of numbers": lambda tmp: _torch_bytes({"w": 1.0}, tmp),
    "another model's weights": lambda tmp: _torch_bytes(Estimator(EstimatorConfig(hidden=8)).state_dict(), tmp),
}


@pytest.mark.parametrize("kind", sorted(WEIGHTS_DAMAGE))
def test_weights_of_the_wrong_kind_are_a_checkpoint_error(kind, valid, tmp_path, capsys):
    folder = _copy(valid, tmp_path)
    (folder / WEIGHTS).write_bytes(WEIGHTS_DAMAGE[kind](tmp_path))
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(folder)
    assert str(folder) in str(info.value) and "weights_only=False" not in str(info.value)
    assert "PAYLOAD RAN" not in capsys.readouterr().out


def test_a_pickle_payload_is_named_and_never_run(valid, tmp_path, capsys):
    folder = _copy(valid, tmp_path)
    (folder / WEIGHTS).write_bytes(_torch_bytes({"w": Payload()}, tmp_path))
    with pytest.raises(CheckpointError, match="a pickle payload"):
        load_checkpoint(folder)
    assert "PAYLOAD RAN" not in capsys.readouterr().out


CONFIG_DAMAGE = {
    "empty": b"",
    "whitespace": b"  \n",
    "invalid JSON": b"{'model': 1}",
    "truncated": None,  # the valid file cut in half
    "a JSON list": b"[1, 2]",
    "a JSON string": b'"model"',
    "no model key": b'{"format_version": 1}',
    "model a list": b'{"format_version": 1, "model": [4]}',
    "another format": b'{"format_version": 2, "model": {}}',
    "format true": b'{"format_version": true, "model": {}}',
    "unknown model keys": b'{"format_version": 1, "model": {"width": 4}}',
    "hidden a string": b'{"format_version": 1, "model": {"hidden": "x"}}',
    "an ensemble of nothing usable": b'{"format_version": 1, "model": {"ensemble": 3}}',
    "binary": bytes(range(128, 256)),
    "deeply nested": b"[" * 100_000,
}


@pytest.mark.parametrize("kind", sorted(CONFIG_DAMAGE))
def test_a_damaged_config_is_a_checkpoint_error(kind, valid, tmp_path):
    folder = _copy(valid, tmp_path)
    data = CONFIG_DAMAGE[kind]
    if data is None:
        whole = (valid / CONFIG).read_bytes()
        data = whole[: len(whole) // 2]
    (folder / CONFIG).write_bytes(data)
    with pytest.raises(CheckpointError, match=str(folder / CONFIG)):
        load_checkpoint(folder)


def test_the_missing_model_key_and_a_non_object_say_what_was_found(valid, tmp_path):
    folder = _copy(valid, tmp_path)
    (folder / CONFIG).write_text('{"format_version": 1}')
    with pytest.raises(CheckpointError, match="expected a 'model' object .*, found no 'model' entry"):
        load_checkpoint(folder)
    (folder / CONFIG).write_text("[]")
    with pytest.raises(CheckpointError, match="expected a JSON object, found a JSON list"):
        load_checkpoint(folder)
    (folder / CONFIG).write_text("")
    with pytest.raises(CheckpointError, match="found an empty file"):
        load_checkpoint(folder)


def test_folders_and_files_in_the_wrong_place_are_named(valid, tmp_path):
    with pytest.raises(CheckpointError, match="expected a checkpoint folder"):
        load_checkpoint(valid / CONFIG)
    folder = _copy(valid, tmp_path)
    (folder / WEIGHTS).unlink()
    (folder / WEIGHTS).mkdir()
    with pytest.raises(CheckpointError, match="found a directory"):
        load_checkpoint(folder)
    with pytest.raises(FileNotFoundError, match="not a grasp-belief checkpoint"):
        load_checkpoint(tmp_path / "nowhere")


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
def test_random_config_bytes_are_refused_with_a_checkpoint_error(data, valid, tmp_path):
    folder = tmp_path / "fuzz"
    if not folder.exists():
        shutil.copytree(valid, folder)
    (folder / CONFIG).write_bytes(data)
    with pytest.raises(CheckpointError, match="config.json"):
        load_checkpoint(folder)


# Integers stay small: a config asking for a huge network is refused only once building it fails.
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 300) | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=10,
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=JSON_VALUES)
def test_any_json_model_entry_loads_or_is_a_checkpoint_error(model, valid, tmp_path):
    folder = tmp_path / "fuzz"
    if not folder.exists():
        shutil.copytree(valid, folder)
    (folder / CONFIG).write_text(json.dumps({"format_version": 1, "model": model}))
    with pytest.raises(CheckpointError, match="config.json|weights"):
        load_checkpoint(folder)  # the tiny weights fit no other config than TINY's

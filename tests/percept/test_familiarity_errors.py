"""Damaged familiarity files: Familiarity.load raises CheckpointError naming the file."""

import json
from pathlib import Path

import numpy as np
import pytest

from percept.checkpoint import CheckpointError
from percept.familiarity import FAMILIARITY_FILE, Familiarity
from tests.damage import npz_damage

SHIPPED = Path(__file__).resolve().parents[2] / "models" / "standard" / FAMILIARITY_FILE


@pytest.mark.parametrize("kind", sorted(npz_damage(b"x" * 200)))
def test_a_damaged_familiarity_file_is_a_checkpoint_error(kind, tmp_path, capsys):
    (tmp_path / FAMILIARITY_FILE).write_bytes(npz_damage(SHIPPED.read_bytes())[kind])
    with pytest.raises(CheckpointError) as info:
        Familiarity.load(tmp_path)
    assert str(tmp_path / FAMILIARITY_FILE) in str(info.value)
    assert "PAYLOAD RAN" not in capsys.readouterr().out


def _rewrite(tmp_path: Path, change) -> None:
    with np.load(SHIPPED, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["metadata"]))
    arrays["metadata"] = np.array(json.dumps(change(meta)))
    np.savez(tmp_path / FAMILIARITY_FILE, **arrays)


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        (lambda m: {**m, "version": 99}, "familiarity version 99"),
        (lambda m: [1, 2], "familiarity version 'list'"),
        (lambda m: {k: v for k, v in m.items() if k != "prior"}, "missing or bad entries"),
        (lambda m: {**m, "config": {"nonsense": 1}}, "missing or bad entries"),
    ],
)
def test_a_familiarity_file_with_bad_metadata_says_what_was_found(change, fragment, tmp_path):
    _rewrite(tmp_path, change)
    with pytest.raises(CheckpointError, match=fragment):
        Familiarity.load(tmp_path)
    _rewrite(tmp_path, lambda m: m)
    assert Familiarity.load(tmp_path) is not None  # the unchanged metadata loads

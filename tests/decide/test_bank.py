import dataclasses
import json

import numpy as np
import pytest

from decide import BankSource, Belief, ProbeBank, estimate_rho
from tests.decide.banks import synthetic_bank


def test_bank_round_trip(tmp_path):
    bank = synthetic_bank(n=10)
    path = bank.save(tmp_path / "bank.npz")
    back = ProbeBank.load(path)
    for name in ("stiffness", "shape", "mean", "var", "probs", "seed"):
        np.testing.assert_array_equal(getattr(back, name), getattr(bank, name))
    assert back.metadata["split"] == "synthetic" and back.rho == 0.3
    assert back.prior == Belief(99.0, 3332.0, (1 / 3, 1 / 3, 1 / 3))
    assert back.belief(3, 4) == bank.belief(3, 4)


def test_bad_banks_are_refused(tmp_path):
    bank = synthetic_bank(n=4)
    with pytest.raises(ValueError, match="'var' must have shape"):
        ProbeBank(bank.stiffness, bank.shape, bank.mean, bank.var[:, :2], bank.probs, bank.seed)
    with pytest.raises(ValueError, match="> 0"):
        ProbeBank(bank.stiffness, bank.shape, bank.mean, -bank.var, bank.probs, bank.seed)
    path = bank.save(tmp_path / "b.npz")
    with np.load(path) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays.pop("metadata")))
    np.savez(tmp_path / "old.npz", **arrays, metadata=np.array(json.dumps({**meta, "schema_version": 0})))
    with pytest.raises(ValueError, match="bank schema 0"):
        ProbeBank.load(tmp_path / "old.npz")
    with pytest.raises(IndexError, match="holds 5 grasps"):
        BankSource(bank).probe(0, 5)


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.6])
def test_estimate_rho_recovers_the_within_object_correlation(rho):
    assert estimate_rho(synthetic_bank(n=600, rho=rho, seed=1)) == pytest.approx(rho, abs=0.07)


def test_estimate_rho_needs_repeated_grasps():
    with pytest.raises(ValueError, match=">= 2 grasps"):
        estimate_rho(synthetic_bank(n=10, probes=1))


def test_a_json_bank_round_trips_exactly_and_is_plain_json(tmp_path):
    bank = synthetic_bank(n=6)
    big = np.arange(bank.seed.size, dtype=np.uint64).reshape(bank.seed.shape) + np.uint64(2**64 - 100)
    bank = dataclasses.replace(bank, seed=big)  # 64-bit seeds, as the simulator draws them
    path = bank.save(tmp_path / "bank.json")
    doc = json.loads(path.read_text())  # plain JSON: any language reads it
    assert doc["metadata"]["shapes"] == ["cylinder", "box", "sphere"] and len(doc["mean"]) == 6
    back = ProbeBank.load(path)
    for name in ("stiffness", "shape", "mean", "var", "probs", "seed"):
        np.testing.assert_array_equal(getattr(back, name), getattr(bank, name))  # floats written exactly
    assert back.rho == bank.rho and back.belief(2, 3) == bank.belief(2, 3)
    assert bank.save(tmp_path / "again.json").read_bytes() == path.read_bytes()  # same bank, same bytes
    doc["metadata"]["schema_version"] = 0
    (tmp_path / "old.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="bank schema 0"):
        ProbeBank.load(tmp_path / "old.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a probe bank"):
        ProbeBank.load(tmp_path / "list.json")

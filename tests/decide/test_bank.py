import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import decide
from decide import BANK_SCHEMA, BankSource, Belief, ProbeBank, estimate_rho
from tests.decide.banks import synthetic_bank, with_shift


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


# Schema-1 banks: the one still shipped without scores, and the banks shipped before the shift score.
SCHEMA_1 = [
    Path(decide.__file__).resolve().parent / "banks" / "val_standard.npz",
    *sorted((Path(__file__).resolve().parents[1] / "scenarios" / "data").glob("*_before_familiarity.npz")),
]


def test_banks_are_written_in_schema_2_and_shift_scores_round_trip(tmp_path):
    bank = with_shift(synthetic_bank(n=8), level=1.3, seed=4)
    for name in ("bank.npz", "bank.json"):
        back = ProbeBank.load(bank.save(tmp_path / name))
        assert back.metadata["schema_version"] == BANK_SCHEMA == 2
        np.testing.assert_array_equal(back.shift, bank.shift)  # exact, in both formats
        assert back.belief(5, 2) == bank.belief(5, 2) and back.belief(5, 2).shift == bank.shift[5, 2]
    plain = ProbeBank.load(synthetic_bank(n=3).save(tmp_path / "plain.npz"))
    assert plain.shift is None and plain.belief(1, 1).shift is None


@pytest.mark.parametrize("path", SCHEMA_1, ids=[p.name for p in SCHEMA_1])
def test_schema_1_banks_load_as_familiar(path):
    bank = ProbeBank.load(path)
    assert bank.metadata["schema_version"] == 1 and bank.shift is None
    assert BankSource(bank).probe(0, 0).shift is None


def test_a_schema_1_bank_loads_and_is_saved_again_as_schema_2(tmp_path):
    bank = synthetic_bank(n=4)
    for suffix in (".npz", ".json"):
        path = bank.save(tmp_path / f"new{suffix}")
        old = tmp_path / f"old{suffix}"
        _rewrite_schema(path, old, 1)
        loaded = ProbeBank.load(old)
        assert loaded.shift is None and loaded.belief(2, 1) == bank.belief(2, 1)
        again = ProbeBank.load(loaded.save(tmp_path / f"again{suffix}"))
        assert again.metadata["schema_version"] == 2
    scored = with_shift(bank).save(tmp_path / "scored.npz")
    _rewrite_schema(scored, tmp_path / "bad.npz", 1)
    with pytest.raises(ValueError, match="schema-1 bank holds no 'shift'"):
        ProbeBank.load(tmp_path / "bad.npz")
    _rewrite_schema(scored, tmp_path / "future.npz", 3)
    with pytest.raises(ValueError, match=r"bank schema 3, expected one of \(1, 2\)"):
        ProbeBank.load(tmp_path / "future.npz")


def _rewrite_schema(src, dst, schema):
    if src.suffix == ".json":
        doc = json.loads(src.read_text())
        doc["metadata"]["schema_version"] = schema
        dst.write_text(json.dumps(doc))
        return
    with np.load(src) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays.pop("metadata")))
    np.savez(dst, **arrays, metadata=np.array(json.dumps({**meta, "schema_version": schema})))


@pytest.mark.parametrize(
    ("shift", "fragment"),
    [
        (np.ones((4, 4)), r"'shift' must have shape \(4, 5\)"),
        (-np.ones((4, 5)), "finite and >= 0, got -1.0 at object 0, grasp 0"),
        (np.where(np.eye(4, 5) > 0, np.nan, 1.0), "finite and >= 0, got nan at object 0, grasp 0"),
        (np.full((4, 5), np.inf), "finite and >= 0"),
        (np.full((4, 5), "a"), "must hold shift scores"),
    ],
)
def test_bad_shift_arrays_are_refused(shift, fragment):
    bank = synthetic_bank(n=4)
    with pytest.raises(ValueError, match=fragment):
        dataclasses.replace(bank, shift=shift)


def test_sources_and_the_fused_memo_carry_the_scores(tmp_path):
    from decide import FusedPrefixes, ProbeOrders, fuse

    bank = with_shift(synthetic_bank(n=6, probes=4), seed=9)
    src = BankSource(ProbeBank.load(bank.save(tmp_path / "b.npz")))
    replay = ProbeOrders(src, 4)
    assert replay.probe(4 * 2 + 1, 0).shift == bank.shift[2, 1]  # order 1 of object 2 starts at its grasp 1
    memo = FusedPrefixes(replay)
    want = fuse([replay.probe(9, j) for j in range(3)], src.prior, rho=src.rho)
    assert memo(9, 3) == want and want.shift == pytest.approx(np.mean(bank.shift[2, [1, 2, 3]]), rel=1e-12)

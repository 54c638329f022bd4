"""The comparison's fast replays change no number of its report."""

import gc
import json
import weakref

import pytest

import scenarios.closed_loop as closed_loop
from decide import BankSource, CostConfig, GripConfig, MixedSource
from tests.decide.banks import shifted_bank, synthetic_bank, with_shift


def _both(monkeypatch, fn):
    """``fn()`` with the plain loop, then with the fast replays."""
    out = []
    for fast in (False, True):
        monkeypatch.setattr(closed_loop, "FAST_REPLAYS", fast)
        out.append(fn())
    return out


def _worlds():
    familiar = BankSource(with_shift(synthetic_bank(n=40, probes=4, rho=0.3, seed=1), seed=2))
    shifted = BankSource(shifted_bank(n=20, probes=4, rho=0.3, seed=3))
    test = MixedSource([("familiar", familiar, 0.8), ("shifted", shifted, 0.2)], 120, seed=0)
    val_f = BankSource(with_shift(synthetic_bank(n=40, probes=4, rho=0.3, seed=11), seed=12))
    val_s = BankSource(shifted_bank(n=20, probes=4, rho=0.3, seed=13))
    val = MixedSource([("familiar", val_f, 0.8), ("shifted", val_s, 0.2)], 120, seed=1)
    return test, val


@pytest.mark.parametrize("orders", [1, "all"])
def test_the_comparison_is_the_same_with_and_without_the_fast_replays(monkeypatch, orders):
    test, val = _worlds()
    plain, fast = _both(monkeypatch, lambda: closed_loop.compare(test, val, n_boot=50, orders=orders))
    assert fast == plain
    assert json.dumps(fast) == json.dumps(plain)  # to the last digit the report writes


def test_the_hand_overs_tuning_is_the_same_with_and_without_the_fast_replays(monkeypatch):
    _, val = _worlds()
    grip = GripConfig()
    costs = [CostConfig(), CostConfig(c_abstain=0.1), CostConfig(c_abstain=0.5)]
    plain, fast = _both(monkeypatch, lambda: closed_loop.tune_abstain(val, grip, costs, 0.95, 3))
    assert fast == plain
    assert any(row["max_shift"] is not None for _, rows in fast for row in rows)  # bounds were tried


def test_a_comparisons_memos_and_replays_go_with_its_sources(monkeypatch):
    # compare replays every bank in orders of its grasps: new sources each time, whose memos and
    # replays must not outlive them.
    test, val = _worlds()
    made = []
    replayed = closed_loop._replayed

    def spy(source, orders):
        out = replayed(source, orders)
        made.extend(weakref.ref(s) for s in (out, *getattr(out, "sources", ())) if s is not None)
        return out

    monkeypatch.setattr(closed_loop, "_replayed", spy)
    closed_loop.compare(test, val, n_boot=10, orders="all")
    gc.collect()
    assert made and all(ref() is None for ref in made)
    assert vars(test.sources[0]).get("_closed_loop_memo") is None  # the caller's sources are untouched here


def test_the_memos_kept_on_a_source_can_be_forgotten():
    source = BankSource(synthetic_bank(n=10, probes=3, seed=5))
    grip = GripConfig()
    memo, replay = closed_loop._memo(source), closed_loop._replay(source, grip)
    assert closed_loop._memo(source) is memo and closed_loop._replay(source, grip) is replay
    closed_loop.clear_memos(source, object())  # anything else: nothing to forget
    assert closed_loop._memo(source) is not memo and closed_loop._replay(source, grip) is not replay

"""The closed loop: probe, fuse, ask the planner, grip; and its outcome statistics.

Per object: reset the planner (and tell an oracle the truth), take grasp 0, then repeat
``fuse -> planner.decide(fused, probes_used)`` until it grips or ``max_probes`` grasps are
made; a re-probe asked for at the maximum grips at the grip rule's depth instead (the same
convention as the Gymnasium environment). The grip's outcome follows
:func:`decide.outcome.grip_outcome`; the cost is ``c_probe`` per grasp plus ``c_fail`` for a
crush or a drop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from decide.fusion import fuse
from decide.grip import grip_rule
from decide.outcome import CostConfig, GripConfig, Outcome, grip_outcome, realised_cost
from decide.planners import DEFAULT_MAX_PROBES, Grip, Planner, Reprobe
from decide.sources import ProbeSource

BOOTSTRAP = 1000


@dataclass(frozen=True)
class ObjectResult:
    """What happened to one object."""

    obj: int
    probes: int
    depth_m: float
    outcome: Outcome
    cost: float


def run_object(
    planner: Planner,
    source: ProbeSource,
    obj: int,
    *,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    max_probes: int = DEFAULT_MAX_PROBES,
) -> ObjectResult:
    """Run the loop on one object."""
    grip = grip or GripConfig()
    costs = costs or CostConfig()
    limit = max_probes if source.max_probes is None else min(max_probes, source.max_probes)
    if limit < 1:
        raise ValueError(f"max_probes={max_probes} must be >= 1")
    truth = source.truth(obj)
    planner.reset()
    if hasattr(planner, "observe_truth"):
        planner.observe_truth(truth.stiffness, truth.shape)
    beliefs = []
    while True:
        beliefs.append(source.probe(obj, len(beliefs)))
        fused = fuse(beliefs, source.prior, rho=source.rho)
        action = planner.decide(fused, len(beliefs))
        if isinstance(action, Grip):
            depth = action.depth_m
            break
        if not isinstance(action, Reprobe):
            raise TypeError(f"planner {planner!r} returned {action!r}; expected Reprobe() or Grip(depth_m)")
        if len(beliefs) >= limit:
            depth = grip_rule(fused, grip).depth_m
            break
    outcome = grip_outcome(truth.stiffness, truth.shape, depth, grip)
    return ObjectResult(obj, len(beliefs), depth, outcome, realised_cost(outcome, len(beliefs), costs))


def run_policy(
    planner: Planner, source: ProbeSource, objects: Sequence[int] | None = None, **kwargs: object
) -> list[ObjectResult]:
    """Run the loop on every object (or on ``objects``)."""
    objects = range(source.n_objects) if objects is None else objects
    return [run_object(planner, source, i, **kwargs) for i in objects]


def _rates(probes: np.ndarray, outcome: np.ndarray, cost: np.ndarray) -> dict[str, float]:
    return {
        "success": float((outcome == 0).mean()),
        "crush": float((outcome == 1).mean()),
        "drop": float((outcome == 2).mean()),
        "failure": float((outcome != 0).mean()),
        "mean_probes": float(probes.mean()),
        "expected_cost": float(cost.mean()),
    }


def summarise(results: Sequence[ObjectResult], n_boot: int = BOOTSTRAP, seed: int = 0) -> dict:
    """Outcome rates, mean probes and expected cost over objects.

    Each entry is ``{"value", "lo", "hi"}``: the statistic and its 95 % percentile-bootstrap
    interval over objects. Keys: success, crush, drop, failure, mean_probes, expected_cost.
    """
    if not results:
        raise ValueError("no results to summarise")
    code = {Outcome.SUCCESS: 0, Outcome.CRUSH: 1, Outcome.DROP: 2}
    probes = np.array([r.probes for r in results], dtype=float)
    outcome = np.array([code[r.outcome] for r in results])
    cost = np.array([r.cost for r in results])
    value = _rates(probes, outcome, cost)
    if n_boot == 0:  # point values only
        out = {k: {"value": v, "lo": v, "hi": v} for k, v in value.items()}
        out["objects"] = len(results)
        return out
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(results), (n_boot, len(results)))
    draws = {k: [] for k in value}
    for row in idx:
        for k, v in _rates(probes[row], outcome[row], cost[row]).items():
            draws[k].append(v)
    out = {
        k: {"value": v, "lo": float(np.percentile(draws[k], 2.5)), "hi": float(np.percentile(draws[k], 97.5))}
        for k, v in value.items()
    }
    out["objects"] = len(results)
    return out


def paired_cost_difference(
    a: Sequence[ObjectResult], b: Sequence[ObjectResult], n_boot: int = BOOTSTRAP, seed: int = 0
) -> dict[str, float]:
    """Mean per-object cost of ``a`` minus that of ``b`` on the same objects, with a paired bootstrap.

    Resampling objects (not the two policies separately) keeps what the objects share, so the
    interval is much narrower than the difference of two independent intervals.
    Returns ``{"value", "lo", "hi"}`` (95 % percentile interval).
    """
    if not a or [r.obj for r in a] != [r.obj for r in b]:
        raise ValueError(f"need results on the same objects in the same order, got {len(a)} and {len(b)}")
    d = np.array([x.cost - y.cost for x, y in zip(a, b, strict=True)])
    return _mean_interval(d, n_boot, np.random.default_rng(seed))


def _mean_interval(values: np.ndarray, n_boot: int, rng: np.random.Generator) -> dict[str, float]:
    """Mean of per-object values and its 95 % percentile-bootstrap interval over objects."""
    value = float(values.mean())
    if n_boot == 0:
        return {"value": value, "lo": value, "hi": value}
    means = values[rng.integers(0, len(values), (n_boot, len(values)))].mean(1)
    return {"value": value, "lo": float(np.percentile(means, 2.5)), "hi": float(np.percentile(means, 97.5))}


def reprobe_value_check(
    planner: Planner,
    source: ProbeSource,
    *,
    probes_used: int = 1,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    n_boot: int = BOOTSTRAP,
    seed: int = 0,
) -> dict:
    """The value of one more probe as a planner predicts it, against what the source realises.

    For every object, after ``probes_used`` grasps fused: the predicted drop in failure cost
    (``planner.expected_drop``, the expected-cost planner's preposterior) and the realised
    one, ``c_fail (fail(grip now) - fail(grip after one more grasp))`` with the grip rule's
    depth both times. Averaged over all objects, and over those the planner re-probes at that
    point (the decisions that cost it a probe); the realised means carry 95 % bootstrap
    intervals over objects. A preposterior that over-values probes shows ``predicted`` above
    the interval, one that under-values them below it.

    Returns:
        ``{"probes_used", "all": {...}, "reprobed": {...}}``, each part with ``objects``,
        ``predicted`` (mean) and ``realised`` (``{"value", "lo", "hi"}``; None when empty).
    """
    if not callable(getattr(planner, "expected_drop", None)):
        raise TypeError(f"planner {planner!r} has no expected_drop(belief, probes_used): nothing to check")
    grip = grip or GripConfig()
    costs = costs or CostConfig()
    if probes_used < 1:
        raise ValueError(f"probes_used={probes_used} must be >= 1")
    if source.max_probes is not None and source.max_probes < probes_used + 1:
        raise ValueError(f"the source holds {source.max_probes} grasps per object; the check needs {probes_used + 1}")
    predicted, realised, reprobed = [], [], []
    for obj in range(source.n_objects):
        truth = source.truth(obj)
        beliefs = [source.probe(obj, j) for j in range(probes_used + 1)]
        now = fuse(beliefs[:probes_used], source.prior, rho=source.rho)
        after = fuse(beliefs, source.prior, rho=source.rho)
        fails = [
            grip_outcome(truth.stiffness, truth.shape, grip_rule(b, grip).depth_m, grip) != Outcome.SUCCESS
            for b in (now, after)
        ]
        planner.reset()
        predicted.append(planner.expected_drop(now, probes_used))
        realised.append(costs.c_fail * (float(fails[0]) - float(fails[1])))
        reprobed.append(isinstance(planner.decide(now, probes_used), Reprobe))
    predicted, realised, reprobed = np.array(predicted), np.array(realised), np.array(reprobed)
    rng = np.random.default_rng(seed)

    def part(mask: np.ndarray) -> dict:
        if not mask.any():
            return {"objects": 0, "predicted": None, "realised": None}
        interval = _mean_interval(realised[mask], n_boot, rng)
        return {"objects": int(mask.sum()), "predicted": float(predicted[mask].mean()), "realised": interval}

    return {"probes_used": probes_used, "all": part(np.ones(len(realised), bool)), "reprobed": part(reprobed)}


RELIABILITY_EDGES = (0.0, 0.5, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999, 1.0)
"""Bin edges of the grip rule's success probability in :func:`success_reliability`."""


def success_reliability(
    source: ProbeSource,
    *,
    probes_used: int = 1,
    grip: GripConfig | None = None,
    edges: Sequence[float] = RELIABILITY_EDGES,
) -> dict:
    """How far the grip rule's success probability can be trusted: predicted against realised.

    For every object, the first ``probes_used`` grasps are fused and gripped at the grip
    rule's depth; objects are binned by the success probability the rule claims, and each
    bin's realised success rate is set beside its mean claim. A threshold planner acts on
    this number, so a bin whose realised rate sits far below its claim is a set of failures
    that no threshold setting can single out without re-probing the objects around it.

    Returns:
        ``{"probes_used", "brier", "bins": [{"lo", "hi", "objects", "predicted", "realised"}]}``
        (``predicted``/``realised`` None for an empty bin; ``hi`` is inclusive in the last bin).
    """
    grip = grip or GripConfig()
    if probes_used < 1:
        raise ValueError(f"probes_used={probes_used} must be >= 1")
    if source.max_probes is not None and source.max_probes < probes_used:
        raise ValueError(f"the source holds {source.max_probes} grasps per object; asked for {probes_used}")
    e = np.asarray(edges, float)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0) or e[0] < 0.0 or e[-1] > 1.0:
        raise ValueError(f"edges must be increasing probabilities in [0, 1], got {tuple(edges)}")
    claimed, success = [], []
    for obj in range(source.n_objects):
        truth = source.truth(obj)
        fused = fuse([source.probe(obj, j) for j in range(probes_used)], source.prior, rho=source.rho)
        choice = grip_rule(fused, grip)
        claimed.append(choice.p_success)
        success.append(grip_outcome(truth.stiffness, truth.shape, choice.depth_m, grip) == Outcome.SUCCESS)
    claimed, success = np.array(claimed), np.array(success, float)
    which = np.clip(np.searchsorted(e, claimed, side="right") - 1, 0, len(e) - 2)
    bins = []
    for b in range(len(e) - 1):
        m = which == b
        bins.append(
            {
                "lo": float(e[b]),
                "hi": float(e[b + 1]),
                "objects": int(m.sum()),
                "predicted": float(claimed[m].mean()) if m.any() else None,
                "realised": float(success[m].mean()) if m.any() else None,
            }
        )
    return {"probes_used": probes_used, "brier": float(np.mean((claimed - success) ** 2)), "bins": bins}

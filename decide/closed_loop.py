"""The closed loop: probe, fuse, ask the planner, grip or hand over; and its outcome statistics.

Per object: reset the planner (and tell an oracle the truth), take grasp 0, then repeat
``fuse -> planner.decide(fused, probes_used)`` until it grips or abstains, or ``max_probes``
grasps are made; a re-probe asked for at the maximum grips at the grip rule's depth instead
(:func:`episode_step`, the step the Gymnasium environment takes too). The grip's outcome follows
:func:`decide.outcome.grip_outcome`; the cost is ``c_probe`` per grasp plus ``c_fail`` for a
crush or a drop, or ``c_abstain`` for an abstention (:func:`decide.outcome.realised_cost`).
An abstention is counted apart: it is neither a success nor a failure.

Results carry a ``group``: the object they belong to when a source replays one object several
times (:class:`decide.sources.ProbeOrders`, :class:`decide.sources.MixedSource`); bootstrap
intervals resample groups, so episodes that share an object's grasps are never counted as
independent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from decide.beliefs import Belief
from decide.fusion import PrefixFusion, fuse
from decide.grip import grip_rule
from decide.outcome import CostConfig, GripConfig, Outcome, grip_outcome, realised_cost
from decide.planners import DEFAULT_MAX_PROBES, Abstain, Grip, Planner, Reprobe, ThresholdPlanner
from decide.sources import ObjectTruth, ProbeSource

BOOTSTRAP = 1000


@dataclass(frozen=True)
class ObjectResult:
    """What happened to one object (``group``: the source's object behind it, for intervals).

    ``depth_m`` is the grip's depth (m), None for an abstention (``outcome`` ABSTAIN).
    """

    obj: int
    probes: int
    depth_m: float | None
    outcome: Outcome
    cost: float
    group: int | None = None

    def __post_init__(self) -> None:
        if self.group is None:
            object.__setattr__(self, "group", self.obj)


class FusedPrefixes:
    """Memo of a deterministic source's fused beliefs: (object, n) -> fuse of its first n grasps.

    A sweep runs many planners over the same objects; each asks for the same prefixes, so the
    memo fuses each once, and each grasp's terms once for all its object's prefixes
    (:class:`decide.fusion.PrefixFusion`: the same beliefs as :func:`decide.fuse`, to the last
    bit). Only for sources whose ``probe(i, j)`` never changes (banks).
    """

    def __init__(self, source: ProbeSource) -> None:
        self.source = source
        self._grasps: dict[int, PrefixFusion] = {}
        self._fused: dict[tuple[int, int], Belief] = {}

    def __call__(self, obj: int, n: int) -> Belief:
        """The fused belief of object ``obj``'s first ``n`` (>= 1) grasps."""
        key = (obj, n)
        hit = self._fused.get(key)
        if hit is None:
            grasps = self._grasps.get(obj)
            if grasps is None:
                grasps = self._grasps[obj] = PrefixFusion(self.source.prior, self.source.rho)
            while len(grasps) < n:
                grasps.add(self.source.probe(obj, len(grasps)))
            hit = self._fused[key] = grasps.fused(n)
        return hit


def episode_step(
    action: object,
    posterior: Belief,
    n: int,
    limit: int,
    truth: ObjectTruth,
    grip: GripConfig,
    planner: object = None,
) -> tuple[float | None, Outcome] | None:
    """One decision of an episode: None to grasp again, else the end's grip depth (None: abstain) and outcome.

    ``action`` is what ``planner`` decided after ``n`` grasps fused into ``posterior``: a
    :class:`Reprobe` below ``limit`` grasps goes on; at the limit it grips at the grip rule's
    depth instead. :func:`run_object` and :class:`decide.env.RegraspEnv` both take this step.

    Raises:
        TypeError: For an action that is none of Reprobe, Grip or Abstain.
    """
    if isinstance(action, Grip):
        depth: float | None = action.depth_m
    elif isinstance(action, Abstain):
        depth = None
    elif not isinstance(action, Reprobe):
        raise TypeError(f"planner {planner!r} returned {action!r}; expected Reprobe(), Grip(depth_m) or Abstain()")
    elif n < limit:
        return None
    else:
        depth = grip_rule(posterior, grip).depth_m
    outcome = Outcome.ABSTAIN if depth is None else grip_outcome(truth.stiffness, truth.shape, depth, grip)
    return depth, outcome


def run_object(
    planner: Planner,
    source: ProbeSource,
    obj: int,
    *,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    max_probes: int = DEFAULT_MAX_PROBES,
    fused: FusedPrefixes | None = None,
) -> ObjectResult:
    """Run the loop on one object (``fused``: a memo of ``source``'s fused beliefs to reuse)."""
    grip = grip or GripConfig()
    costs = costs or CostConfig()
    held = source.max_probes
    limit = max_probes if held is None else min(max_probes, held)
    if limit < 1:
        raise ValueError(f"max_probes={max_probes} must be >= 1")
    if fused is not None and fused.source is not source:
        raise ValueError("the fused-belief memo belongs to another source")
    truth = source.truth(obj)
    planner.reset()
    if hasattr(planner, "observe_truth"):
        planner.observe_truth(truth.stiffness, truth.shape)
    beliefs: list[Belief] = []
    n, end = 0, None
    while end is None:
        n += 1
        if fused is None:
            beliefs.append(source.probe(obj, n - 1))
            posterior = fuse(beliefs, source.prior, rho=source.rho)
        else:
            posterior = fused(obj, n)
        end = episode_step(planner.decide(posterior, n), posterior, n, limit, truth, grip, planner)
    depth, outcome = end
    return ObjectResult(obj, n, depth, outcome, realised_cost(outcome, n, costs), _group(source, obj))


class ThresholdReplay:
    """The threshold planner's episodes on a memoised source: each setting one vectorised pass.

    :meth:`ThresholdPlanner.decide` at (object, n) reads only the fused prefix belief's shift
    score, standard deviation, shape entropy and the grip rule's answer. Those are worked out
    once per (object, prefix), as the episodes reach them, and every setting's episodes then
    follow from comparisons over all objects at once, instead of a Python loop of planner calls
    per object and setting (a tuning grid replays the same objects some 200 times).

    :meth:`run` returns what :func:`run_policy` returns for the same planner, to the last bit
    (tests compare the two on random banks and settings): a re-probe asked for at the source's
    limit grips at the grip rule's depth, as in :func:`run_object`.

    Args:
        fused: The memo of the source's fused beliefs (the source is ``fused.source``).
        grip: Outcome parameters: of the episodes' grips, and of the planners it replays.
        max_probes: The loop's limit (``run_object``'s ``max_probes``); the source's own
            limit, if lower, holds.
    """

    def __init__(self, fused: FusedPrefixes, grip: GripConfig, max_probes: int = DEFAULT_MAX_PROBES) -> None:
        source = fused.source
        held = source.max_probes
        self.limit = max_probes if held is None else min(max_probes, held)
        if self.limit < 1:
            raise ValueError(f"max_probes={max_probes} must be >= 1")
        self.fused = fused
        self.source = source
        self.grip = grip
        n, limit = source.n_objects, self.limit
        self._groups = [_group(source, obj) for obj in range(n)]
        # Per (object, prefix n - 1): what decide reads, NaN until an episode reaches it (a
        # missing shift score is NaN too: NaN > bound is False, as decide never refuses it).
        self._p = np.full((n, limit), np.nan)
        self._shift = np.full((n, limit), np.nan)
        self._std = np.full((n, limit), np.nan)
        self._entropy = np.full((n, limit), np.nan)
        self._known = np.zeros((n, limit), dtype=bool)
        self._depth: dict[tuple[int, int], float] = {}
        self._outcome: dict[tuple[int, int], Outcome] = {}
        self._stops: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._results: dict[CostConfig, dict[tuple[int, int, bool], ObjectResult]] = {}

    def serves(self, planner: object, source: ProbeSource, grip: GripConfig, max_probes: int) -> bool:
        """Whether :meth:`run` gives ``run_policy(planner, source, grip=grip, max_probes=max_probes)``'s episodes."""
        held = source.max_probes
        limit = max_probes if held is None else min(max_probes, held)
        # Exactly the built-in class: a subclass may decide otherwise.
        return (
            type(planner) is ThresholdPlanner
            and source is self.source
            and limit == self.limit
            and grip == self.grip
            and planner.grip == self.grip
        )

    def run(self, planner: ThresholdPlanner, costs: CostConfig | None = None) -> list[ObjectResult]:
        """Every object's episode under ``planner``, costed under ``costs`` (as :func:`run_policy`)."""
        costs = costs or CostConfig()
        probes, grips = self.stops(planner)
        table = self._results.setdefault(costs, {})
        out = []
        for obj, (n, grips_it) in enumerate(zip(probes.tolist(), grips.tolist(), strict=True)):
            key = (obj, n, grips_it)
            hit = table.get(key)
            if hit is None:
                hit = table[key] = self._result(obj, n, grips_it, costs)
            out.append(hit)
        return out

    def stops(self, planner: ThresholdPlanner) -> tuple[np.ndarray, np.ndarray]:
        """Per object: the probes at which the episode ends, and whether it ends in a grip (else a hand-over)."""
        if planner.grip != self.grip:
            raise ValueError("the planner grips with other outcome parameters than the replay")
        key = (
            planner.max_std,
            planner.max_entropy,
            planner.min_success,
            planner.max_probes,
            planner.abstain_below,
            planner.max_shift,
        )
        hit = self._stops.get(key)
        if hit is None:
            hit = self._stops[key] = self._replay(planner)
        return hit

    def _replay(self, planner: ThresholdPlanner) -> tuple[np.ndarray, np.ndarray]:
        n_objects = self.source.n_objects
        probes = np.zeros(n_objects, dtype=np.int64)
        grips = np.zeros(n_objects, dtype=bool)
        active = np.arange(n_objects)
        for n in range(1, self.limit + 1):
            col = n - 1
            self._fill(active, n)
            p = self._p[active, col]
            # decide's order: the shift bound first (at any n), then the thresholds, then the floor.
            if planner.max_shift is not None:
                unfamiliar = self._shift[active, col] > planner.max_shift
            else:
                unfamiliar = np.zeros(len(active), dtype=bool)
            if n >= planner.max_probes:
                reprobe = np.zeros(len(active), dtype=bool)
            else:
                reprobe = p < planner.min_success
                if planner.max_std < math.inf:
                    reprobe |= self._std[active, col] > planner.max_std
                if planner.max_entropy < 1.0:
                    reprobe |= self._entropies(active, n) > planner.max_entropy
                reprobe &= ~unfamiliar
            grip = ~unfamiliar & ~reprobe & ~(p < planner.abstain_below)
            if n >= self.limit:  # run_object grips at the grip rule's depth on a re-probe at the limit
                grip |= reprobe
                reprobe[:] = False
            ended = ~reprobe
            probes[active[ended]] = n
            grips[active[grip]] = True
            active = active[reprobe]
            if not len(active):
                break
        return probes, grips

    def _fill(self, objects: np.ndarray, n: int) -> None:
        """Work out prefix ``n`` of each of ``objects`` not yet known."""
        col = n - 1
        for obj in objects[~self._known[objects, col]].tolist():
            belief = self.fused(obj, n)
            choice = grip_rule(belief, self.grip)
            self._p[obj, col] = choice.p_success
            self._depth[obj, n] = choice.depth_m
            if belief.shift is not None:
                self._shift[obj, col] = belief.shift
            self._std[obj, col] = belief.std
            self._known[obj, col] = True

    def _entropies(self, objects: np.ndarray, n: int) -> np.ndarray:
        """Shape entropy of prefix ``n`` of each of ``objects`` (only a planner with an entropy bound asks)."""
        col = n - 1
        values = self._entropy[objects, col]
        for i in np.flatnonzero(np.isnan(values)).tolist():
            obj = int(objects[i])
            values[i] = self._entropy[obj, col] = self.fused(obj, n).entropy
        return values

    def _result(self, obj: int, n: int, grips: bool, costs: CostConfig) -> ObjectResult:
        if grips:
            depth: float | None = self._depth[obj, n]
            outcome = self._outcome.get((obj, n))
            if outcome is None:
                truth = self.source.truth(obj)
                outcome = self._outcome[obj, n] = grip_outcome(truth.stiffness, truth.shape, depth, self.grip)
        else:
            depth, outcome = None, Outcome.ABSTAIN
        return ObjectResult(obj, n, depth, outcome, realised_cost(outcome, n, costs), self._groups[obj])


def with_shift_bound(
    results: Sequence[ObjectResult], bound: float | None, fused: FusedPrefixes, costs: CostConfig | None = None
) -> list[ObjectResult]:
    """The episodes of the same planner given a bound on the fused shift score, from those without one.

    For a stateless planner whose bound only hands an object over first thing, at any n, when
    the fused shift score is above it (:class:`ThresholdPlanner`, :class:`ExpectedCostPlanner`):
    with the bound, an episode follows the one without it up to the first prefix scored above
    the bound and hands over there (a prefix without a score is never refused). Exact: the
    planner decides at every prefix before that one as it does without the bound.

    Args:
        results: The planner's episodes without the bound on ``fused.source`` (run with
            ``fused``'s beliefs), costed under ``costs``.
        bound: The bound (None: no bound, the episodes themselves).
        fused: The memo of the source's fused beliefs the episodes saw.
        costs: The costs of the episodes (default :class:`CostConfig()`), for the hand-overs' cost.
    """
    if bound is None:
        return list(results)
    costs = costs or CostConfig()
    out = []
    for r in results:
        for n in range(1, r.probes + 1):
            shift = fused(r.obj, n).shift
            if shift is not None and shift > bound:
                r = ObjectResult(r.obj, n, None, Outcome.ABSTAIN, realised_cost(Outcome.ABSTAIN, n, costs), r.group)
                break
        out.append(r)
    return out


def _group(source: ProbeSource, obj: int) -> int:
    """The source's object behind ``obj`` (itself unless the source replays or mixes objects).

    A source that names it says so by ``group_of(obj)`` (or, as :class:`ProbeOrders` always
    has, ``object_of(obj)``).
    """
    group_of = getattr(source, "group_of", None) or getattr(source, "object_of", None)
    return obj if group_of is None else int(group_of(obj))


def run_policy(
    planner: Planner, source: ProbeSource, objects: Sequence[int] | None = None, **kwargs: object
) -> list[ObjectResult]:
    """Run the loop on every object (or on ``objects``)."""
    objects = range(source.n_objects) if objects is None else objects
    return [run_object(planner, source, i, **kwargs) for i in objects]


_STATISTICS = ("success", "crush", "drop", "failure", "abstain", "mean_probes", "expected_cost")


def summarise(results: Sequence[ObjectResult], n_boot: int = BOOTSTRAP, seed: int = 0) -> dict:
    """Outcome rates, mean probes and expected cost over objects.

    Each entry is ``{"value", "lo", "hi"}``: the statistic and its 95 % percentile-bootstrap
    interval over objects (results of one ``group`` are resampled together). Keys: success,
    crush, drop, failure (crush or drop), abstain (handed over: neither success nor failure;
    success + failure + abstain = 1), mean_probes, expected_cost; and ``objects`` (groups)
    and ``episodes`` (results).
    """
    if not results:
        raise ValueError("no results to summarise")
    per_episode = _per_episode(results)
    value = dict(zip(_STATISTICS, (float(v) for v in per_episode.mean(0)), strict=True))
    groups = [r.group for r in results]
    if n_boot == 0:  # point values only
        out = {k: {"value": v, "lo": v, "hi": v} for k, v in value.items()}
    else:
        means = _resampled_means(per_episode, groups, n_boot, np.random.default_rng(seed))
        lo, hi = np.percentile(means, [2.5, 97.5], axis=0)
        out = {k: {"value": value[k], "lo": float(lo[i]), "hi": float(hi[i])} for i, k in enumerate(_STATISTICS)}
    out["objects"] = len(set(groups))
    out["episodes"] = len(results)
    return out


# Rows of the outcome flags per episode (success, crush, drop, failure, abstain): one per
# Outcome, and a last of zeros for anything that is not an Outcome member (no flag is its).
_FLAG_ROWS = np.array(
    [(o is Outcome.SUCCESS, o is Outcome.CRUSH, o is Outcome.DROP, o.failed, o is Outcome.ABSTAIN) for o in Outcome]
    + [(False,) * 5],
    dtype=float,
)
_FLAG_INDEX = {o: i for i, o in enumerate(Outcome)}


def _per_episode(results: Sequence[ObjectResult]) -> np.ndarray:
    """Every statistic of :func:`summarise` per episode, one row each (its means are the statistics).

    Built by columns, not row by row (a tuning grid summarises some 200 runs of thousands of
    episodes); the same float array as rows of the flags, probes and cost.
    """
    other = len(_FLAG_INDEX)
    index = [_FLAG_INDEX[o] if type(o) is Outcome else other for o in [r.outcome for r in results]]
    out = np.empty((len(results), len(_STATISTICS)))
    out[:, :5] = _FLAG_ROWS[index]
    out[:, 5] = [r.probes for r in results]
    out[:, 6] = [r.cost for r in results]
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
    return _mean_interval(d, n_boot, np.random.default_rng(seed), [r.group for r in a])


def _mean_interval(
    values: np.ndarray, n_boot: int, rng: np.random.Generator, groups: Sequence[int] | None = None
) -> dict[str, float]:
    """Mean of per-episode values and its 95 % percentile-bootstrap interval over objects.

    ``groups`` (one per value) names each value's object; values of one object are
    resampled together. None: every value is its own object.
    """
    value = float(values.mean())
    if n_boot == 0:
        return {"value": value, "lo": value, "hi": value}
    means = _resampled_means(values, range(len(values)) if groups is None else groups, n_boot, rng)
    return {"value": value, "lo": float(np.percentile(means, 2.5)), "hi": float(np.percentile(means, 97.5))}


def _resampled_means(values: np.ndarray, groups: Sequence, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """Means of ``values`` (one row per episode) over ``n_boot`` resamples of objects.

    ``groups`` (one per row) names each row's object; an object is resampled with all its
    rows, and each mean weighs every resampled row equally. Returns ``(n_boot, *values.shape[1:])``.
    """
    keys, inverse = np.unique(np.asarray(groups), return_inverse=True)
    if len(keys) == len(values):  # one episode per object: resample the rows themselves
        return values[rng.integers(0, len(values), (n_boot, len(values)))].mean(1)
    sums = np.zeros((len(keys), *values.shape[1:]))  # resample objects: sums and counts per object
    np.add.at(sums, inverse, values)
    counts = np.bincount(inverse, minlength=len(keys)).astype(float)
    pick = rng.integers(0, len(keys), (n_boot, len(keys)))
    totals = counts[pick].sum(1)
    return sums[pick].sum(1) / totals.reshape(totals.shape + (1,) * (values.ndim - 1))


def reprobe_value_check(
    planner: Planner,
    source: ProbeSource,
    *,
    probes_used: int = 1,
    grip: GripConfig | None = None,
    costs: CostConfig | None = None,
    n_boot: int = BOOTSTRAP,
    seed: int = 0,
    fused: FusedPrefixes | None = None,
) -> dict:
    """The value of one more probe as a planner predicts it, against what the source realises.

    For every object, after ``probes_used`` grasps fused: the predicted drop in failure cost
    (``planner.expected_drop``, the expected-cost planner's preposterior) and the realised
    one, ``c_fail (fail(grip now) - fail(grip after one more grasp))`` with the grip rule's
    depth both times. Averaged over all objects, and over those the planner re-probes at that
    point (the decisions that cost it a probe); the realised means carry 95 % bootstrap
    intervals over objects. A preposterior that over-values probes shows ``predicted`` above
    the interval, one that under-values them below it.

    ``fused``: a memo of ``source``'s fused beliefs to reuse (the same beliefs as fusing here).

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
    if fused is not None and fused.source is not source:
        raise ValueError("the fused-belief memo belongs to another source")
    predicted, realised, reprobed = [], [], []
    for obj in range(source.n_objects):
        truth = source.truth(obj)
        if fused is None:
            beliefs = [source.probe(obj, j) for j in range(probes_used + 1)]
            now = fuse(beliefs[:probes_used], source.prior, rho=source.rho)
            after = fuse(beliefs, source.prior, rho=source.rho)
        else:
            now, after = fused(obj, probes_used), fused(obj, probes_used + 1)
        fails = [
            grip_outcome(truth.stiffness, truth.shape, grip_rule(b, grip).depth_m, grip) != Outcome.SUCCESS
            for b in (now, after)
        ]
        planner.reset()
        predicted.append(planner.expected_drop(now, probes_used))
        realised.append(costs.c_fail * (float(fails[0]) - float(fails[1])))
        reprobed.append(isinstance(planner.decide(now, probes_used), Reprobe))
    predicted, realised, reprobed = np.array(predicted), np.array(realised), np.array(reprobed)
    groups = np.array([_group(source, obj) for obj in range(source.n_objects)])
    rng = np.random.default_rng(seed)

    def part(mask: np.ndarray) -> dict:
        if not mask.any():
            return {"objects": 0, "episodes": 0, "predicted": None, "realised": None}
        interval = _mean_interval(realised[mask], n_boot, rng, groups[mask])
        return {
            "objects": len(set(groups[mask].tolist())),
            "episodes": int(mask.sum()),
            "predicted": float(predicted[mask].mean()),
            "realised": interval,
        }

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

"""Probes from the simulator and the estimator: the live source and probe-bank building.

A probe of object ``i`` (episode ``i`` of a split) is grasp ``j``: ``j = 0`` is the split's
own episode, ``j >= 1`` a re-grasp at a fresh pose (and fresh sensor noise on the noise
splits) from the object's own seed stream (:func:`sim.splits.grasp_spec`). Its belief is the
estimator's output at the final chunk; a checkpoint with a familiarity
(:mod:`percept.familiarity`) gives beliefs with its epistemic term and their shift scores.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from decide import DEFAULT_MAX_PROBES, SHAPES, Belief, ObjectTruth, Planner, ProbeBank, estimate_rho
from decide.closed_loop import run_object
from percept.checkpoint import WEIGHTS, checkpoint_profile, load_checkpoint, training_profile
from percept.evaluation import predict_with_familiarity
from percept.familiarity import FAMILIARITY_FILE, Familiarity
from percept.streaming import StreamingEstimator
from sim.backends import ShardRunner
from sim.dataset import load_split
from sim.episode import EpisodeResult, EpisodeSpec, run_episode, run_episodes
from sim.objects import DEFAULT_OBJECT_MODEL
from sim.profiles import TABLE1
from sim.progress import announce, minutes
from sim.splits import DEFAULT_SEED, TUNING_SPLIT, episode_labels, get_split, grasp_spec

RHO_PROBES = 3  # grasps per validation object used to estimate rho
LIVE_GRASP_S = 1.3  # s per live grasp, models/world on 2 busy cores: 1.2 s simulation (one thread), 0.2 s streaming


def model_fingerprint(model_dir: Path) -> str:
    """SHA-256 of what makes a checkpoint's beliefs: its weights file, and its familiarity if it has one."""
    h = hashlib.sha256((Path(model_dir) / WEIGHTS).read_bytes())
    fam = Path(model_dir) / FAMILIARITY_FILE
    if fam.exists():  # the epistemic term changes every belief
        h.update(fam.read_bytes())
    return h.hexdigest()


def _prior(meta: dict) -> Belief:
    p = meta["prior"]
    return Belief(p["k_mean"], p["k_var"], tuple(p["shape_probs"]))


class LiveSource:
    """A probe source that simulates each grasp and streams it through the estimator."""

    def __init__(
        self,
        split: str,
        model_dir: Path,
        *,
        rho: float = 0.0,
        n_objects: int | None = None,
        base_seed: int = DEFAULT_SEED,
        runner: ShardRunner | None = None,
        workers: int | None = None,
    ) -> None:
        self.split = get_split(split)
        self.runner, self.workers = runner, workers  # where grasps fetched at once run (None: local threads)
        self.model, meta = load_checkpoint(model_dir)
        self._prior = _prior(meta)
        self._profile = training_profile(meta)  # grasp with the profile the model was trained on
        self.familiarity = Familiarity.load(model_dir)
        self._labels = episode_labels(self.split)[: n_objects or self.split.n_episodes]
        self._rho, self._seed = float(rho), base_seed
        self._stream = StreamingEstimator(self.model, familiarity=self.familiarity)
        self._cache: dict[tuple[int, int], Belief] = {}  # grasps are deterministic: simulate each once
        n = self.n_objects
        announce(
            f"grasping {n} objects of {self.split.name!r} live with {model_dir}: every grasp a policy asks for is"
            f" simulated and streamed through the estimator (the first grasp of every object at once, then the"
            f" re-grasps in rounds of every object, on the backend), {n} to {DEFAULT_MAX_PROBES * n} grasps",
            LIVE_GRASP_S * n,
            f"{LIVE_GRASP_S:g} s per grasp, measured on 2 cores; up to {minutes(LIVE_GRASP_S * DEFAULT_MAX_PROBES * n)}"
            f" if the policies ask for {DEFAULT_MAX_PROBES} grasps of every object",
            "A smaller --live N is quicker; a stored bank (--bank, or --split to build one) replays grasps instead.",
        )
        self._bar = tqdm(unit="grasp", desc=f"live {self.split.name}")

    @property
    def n_objects(self) -> int:
        """Objects: the first episodes of the split."""
        return len(self._labels)

    @property
    def max_probes(self) -> None:
        """Unlimited: every re-grasp is simulated."""
        return None

    @property
    def prior(self) -> Belief:
        """The estimator's training prior."""
        return self._prior

    @property
    def rho(self) -> float:
        """Equicorrelation of grasp errors used for fusion."""
        return self._rho

    def truth(self, obj: int) -> ObjectTruth:
        """Stiffness and shape of object ``obj``."""
        lab = self._labels[obj]
        return ObjectTruth(lab.stiffness, lab.shape)

    def probe(self, obj: int, probe: int) -> Belief:
        """Simulate grasp ``probe`` of object ``obj`` and return the final-chunk belief."""
        key = (obj, probe)
        if key not in self._cache:
            self._store(obj, probe, run_episode(self._spec(obj, probe), self._profile))
        return self._cache[key]

    def fetch_first_grasps(self, runner: ShardRunner | None = None, workers: int | None = None) -> int:
        """Simulate the first grasp of every object not yet grasped, all at once; return how many.

        Every policy grasps each object at least once, so none of this is wasted work. A
        ``runner`` or ``workers`` given here become the source's (:meth:`fetch`).
        """
        if runner is not None:
            self.runner = runner
        if workers is not None:
            self.workers = workers
        return self.fetch([(i, 0) for i in range(self.n_objects)])

    def fetch(self, keys: Sequence[tuple[int, int]]) -> int:
        """Simulate the grasps ``(object, probe)`` of ``keys`` not yet made, all at once; return how many.

        On the source's ``runner`` (Ray tasks, :class:`sim.backends.RayBackend`), else on its
        ``workers`` local threads; each grasp is streamed through the estimator here, in the
        order of ``keys``, as :meth:`probe` would.
        """
        todo = list(dict.fromkeys(k for k in keys if k not in self._cache))
        for obj, probe in todo:
            if not (0 <= obj < self.n_objects and probe >= 0):
                raise ValueError(f"no grasp {probe} of object {obj}: {self.n_objects} objects, grasps from 0")
        specs = [self._spec(obj, probe) for obj, probe in todo]
        if not specs:
            return 0
        if self.runner is None:
            results = list(run_episodes(specs, self._profile, DEFAULT_OBJECT_MODEL, workers=self.workers))
        else:
            shards = self.runner.simulate_shards(
                [specs], self._profile, DEFAULT_OBJECT_MODEL, on_episodes=lambda n: None
            )
            results = [r for _, part in shards for r in part]
        for (obj, probe), result in zip(todo, results, strict=True):
            self._store(obj, probe, result)
        return len(todo)

    def prefetch(self, planner: Planner, **loop: object) -> int:
        """Simulate, in rounds of at once, every grasp ``planner`` will ask for; return how many.

        Each round runs the planner on every object over the grasps made so far, notes the
        first grasp each object still lacks, and fetches them all (:meth:`fetch`): the
        re-grasps of all objects at once, one round per grasp the planner adds. The planner
        must decide by the beliefs alone (the built-in ones do: each is reset per object), as
        it is run once per round. ``loop`` goes to :func:`decide.closed_loop.run_object`.
        """
        view, fetched = _GraspsMade(self), 0
        pending = range(self.n_objects)  # an object whose run ended needs no other round
        while pending:
            missing = {}
            for obj in pending:
                try:
                    run_object(planner, view, obj, **loop)
                except _NotYetGrasped as gap:
                    missing[obj] = gap.key
            fetched += self.fetch(list(missing.values()))
            pending = list(missing)
        return fetched

    def _spec(self, obj: int, probe: int) -> EpisodeSpec:
        return grasp_spec(self.split, self._labels[obj], probe, self._seed)

    def _store(self, obj: int, probe: int, result: EpisodeResult) -> None:
        if not result.stable:
            raise RuntimeError(f"grasp {probe} of object {obj} was unstable: {result.warnings}")
        b = self._stream.run(result.obs)[-1]
        self._cache[(obj, probe)] = Belief(b.stiffness_mean, b.stiffness_var, b.shape_probs, b.shift)
        self._bar.update(1)


class _NotYetGrasped(LookupError):
    """A grasp the live source has not simulated yet (:meth:`LiveSource.prefetch`)."""

    def __init__(self, key: tuple[int, int]) -> None:
        super().__init__(f"grasp {key[1]} of object {key[0]} not made yet")
        self.key = key


class _GraspsMade:
    """A live source's grasps made so far, as a probe source that raises on any other."""

    def __init__(self, live: LiveSource) -> None:
        self._live = live
        self.n_objects, self.max_probes = live.n_objects, live.max_probes
        self.prior, self.rho = live.prior, live.rho

    def truth(self, obj: int) -> ObjectTruth:
        return self._live.truth(obj)

    def probe(self, obj: int, probe: int) -> Belief:
        belief = self._live._cache.get((obj, probe))
        if belief is None:
            raise _NotYetGrasped((obj, probe))
        return belief


def model_label(model_dir: Path | str) -> str:
    """How a bank names its model: relative to the working directory where it lies below it, else as given.

    A bank built from ``models/tap`` in a checkout says ``models/tap`` whichever way the path was
    spelled, so a shipped bank names no machine's folders (its fingerprint identifies the weights).
    """
    path = Path(model_dir)
    here = Path.cwd().resolve()
    full = path.resolve()
    return full.relative_to(here).as_posix() if full.is_relative_to(here) else str(path)


def build_bank(
    split: str,
    model_dir: Path,
    probes: int,
    *,
    data_dir: Path | None = None,
    workers: int | None = None,
    rho: float | None = None,
    base_seed: int = DEFAULT_SEED,
    limit: int | None = None,
    backend: ShardRunner | None = None,
) -> ProbeBank:
    """Beliefs of ``probes`` grasps of every object (or the first ``limit``) of ``split``.

    Grasps are simulated into the data-set cache when missing (by ``backend``, see
    :func:`sim.dataset.generate`).

    ``rho`` is stored with the bank; None estimates it from this bank's own grasps (use that
    on the ``val`` split only: thresholds and rho are tuned there, never on a test split).
    """
    if probes < 1:
        raise ValueError(f"probes={probes} must be >= 1")
    model, meta = load_checkpoint(model_dir)
    fam = Familiarity.load(model_dir)
    means, vars_, probs, seeds, shifts = [], [], [], [], []
    truth = None
    for j in range(probes):
        ds = load_split(
            split,
            data_dir,
            limit,
            base_seed=base_seed,
            generate_missing=True,
            workers=workers,
            probe=j,
            backend=backend,
            profile=training_profile(meta),
        )
        if truth is None:
            truth = (ds.stiffness, ds.shape)
        elif not (np.array_equal(truth[0], ds.stiffness) and np.array_equal(truth[1], ds.shape)):
            raise ValueError(f"re-grasp {j} of {split!r} holds other objects than grasp 0")
        mu, var, pr, _, shift = predict_with_familiarity(model, ds.obs, fam)
        means.append(mu[:, -1])
        vars_.append(var[:, -1])
        probs.append(pr[:, -1])
        seeds.append(ds.seed)
        if shift is not None:
            shifts.append(shift[:, -1])
    bank = ProbeBank(
        stiffness=truth[0],
        shape=truth[1],
        mean=np.stack(means, 1),
        var=np.stack(vars_, 1),
        probs=np.stack(probs, 1),
        seed=np.stack(seeds, 1),
        shift=np.stack(shifts, 1) if shifts else None,
        metadata={
            "split": split,
            "model": model_label(model_dir),
            "model_fingerprint": model_fingerprint(model_dir),
            "probes": probes,
            "prior": meta["prior"],
            "base_seed": base_seed,
            "shapes": list(SHAPES),
            "objects": "all" if limit is None else f"first {limit}",
            "epistemic": fam is not None,
        }
        | ({} if checkpoint_profile(meta) == TABLE1.name else {"profile": checkpoint_profile(meta)}),
    )
    est = estimate_rho(bank) if rho is None and probes >= 2 else None
    return bank.with_metadata(
        rho=est if rho is None else float(rho), rho_source="estimated from this bank" if rho is None else "given"
    )


def build_split_bank(
    split: str,
    model_dir: Path,
    probes: int,
    *,
    rho: float | None = None,
    rho_from: Path | None = None,
    base_seed: int = DEFAULT_SEED,
    data_dir: Path | None = None,
    workers: int | None = None,
    backend: ShardRunner | None = None,
    say: Callable[[str], None] = print,
) -> ProbeBank:
    """:func:`build_bank` of ``split`` with the rho its beliefs are fused with (``probe-bank``).

    ``rho`` given: stored as it is. Else a validation split's bank estimates its own; any
    other split's takes the rho of the (validation) bank ``rho_from``, or, without one, the
    rho estimated on a :data:`~sim.splits.TUNING_SPLIT` bank of :data:`RHO_PROBES` grasps per
    object (built first, saying so through ``say``): rho is never tuned on a test split.
    """
    sim = {"data_dir": data_dir, "workers": workers, "backend": backend}
    if rho is None and get_split(split).role != "val":
        if rho_from is not None:
            rho = ProbeBank.load(rho_from).rho
        else:
            say(f"estimating rho from a {TUNING_SPLIT} bank of {RHO_PROBES} grasps per object")
            rho = build_bank(TUNING_SPLIT, model_dir, RHO_PROBES, **sim).rho
    return build_bank(split, model_dir, probes, rho=rho, base_seed=base_seed, **sim)

"""Where the generator's episodes are simulated: the local thread pool, or Ray tasks on a cluster.

:func:`sim.dataset.generate` decides which shards are missing, copies what is already on
disk and writes every shard and the final file itself; a backend only simulates the
episodes of each missing shard. ``local`` (``backend=None`` there) is the thread pool of
:func:`sim.episode.run_episodes` in the calling process. :class:`RayBackend` runs them as
Ray tasks of one CPU each and hands the results back through Ray's object store, so the
data directory need only be on the driver's disk; a task whose worker dies is retried
(:data:`MAX_RETRIES`).

Ray is an optional dependency (``pip install 'grasp-belief[ray]'``), imported only when a
Ray backend is opened: :func:`open_backend` joins the cluster named by ``RAY_ADDRESS``
(Ray's own convention) or starts a local Ray, and raises :class:`BackendError` naming the
extra or the address when it cannot.
"""

from __future__ import annotations

import logging
import math
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

from sim.episode import EpisodeResult, EpisodeSpec, run_episodes
from sim.profiles import CommandProfile

BACKENDS = ("local", "ray")
"""The names ``--backend`` takes."""
RAY_EXTRA = "grasp-belief[ray]"
MAX_RETRIES = 3
"""Times a task is run again when its worker process dies (Ray's ``max_retries``)."""
TASKS_PER_CPU = 16
"""Shards are cut into pieces when there would be fewer than this many tasks per CPU: the CPUs
that finish first idle for about half a task at the end, 1 / (2 x 16) = 3 % of the run, where
4 tasks per CPU lost 12 % on one node (docs/experiments/2026-12-17-ray-backend.md). A task's
overhead (about 2 ms) is small beside the seconds of one episode, so pieces may be short."""
WAIT_S = 0.5
"""The driver collects every finished task at most this often (one ``ray.wait`` over thousands
of tasks per finished task would cost more than the tasks)."""
CONNECT_TIMEOUT_S = 5.0
"""How long the reachability check of a ``host:port`` ``RAY_ADDRESS`` waits."""

Simulate = Callable[[Sequence[EpisodeSpec], CommandProfile, str], list[EpisodeResult]]


class BackendError(ValueError):
    """A backend that cannot be used here (Ray not installed, its cluster unreachable).

    A ValueError, so the command line ends it in its one-line error and exit 2.
    """


class ShardRunner(Protocol):
    """Simulates the episodes of shards; :func:`sim.dataset.generate` writes them."""

    def simulate_shards(
        self,
        shards: Sequence[Sequence[EpisodeSpec]],
        profile: CommandProfile,
        object_model: str,
        on_episodes: Callable[[int], Any],
    ) -> Iterator[tuple[int, list[EpisodeResult]]]:
        """Yield ``(shard index, results in spec order)`` as shards finish, in any order.

        ``on_episodes(n)`` is called as ``n`` more episodes are finished (a progress bar).
        """
        ...

    @property
    def cpus(self) -> int:
        """CPUs the episodes run on (for the time estimate)."""
        ...

    def describe(self) -> str:
        """Where the episodes run, in a few words."""
        ...


def simulate_piece(specs: Sequence[EpisodeSpec], profile: CommandProfile, object_model: str) -> list[EpisodeResult]:
    """Simulate episodes one after another in this process: what one Ray task of one CPU runs."""
    return list(run_episodes(specs, profile, object_model, workers=1))


def _run_piece(simulate: Simulate, specs: Sequence[EpisodeSpec], profile: CommandProfile, object_model: str):
    return simulate(specs, profile, object_model)


def piece_size(episodes: int, cpus: int, shard: int) -> int:
    """Episodes per task: a whole shard, or less where that leaves fewer than TASKS_PER_CPU tasks per CPU."""
    return max(1, min(shard, math.ceil(episodes / (TASKS_PER_CPU * max(1, cpus)))))


class RayBackend:
    """Simulate shards as Ray tasks of one CPU each, on the Ray this process is connected to.

    ``simulate`` is the function a task runs (default :func:`simulate_piece`); it must be
    importable on the workers or registered with Ray's pickle by value.
    """

    def __init__(self, *, simulate: Simulate = simulate_piece, max_retries: int = MAX_RETRIES) -> None:
        import ray

        if not ray.is_initialized():
            raise BackendError("the Ray backend needs a connected Ray; open it with sim.backends.open_backend('ray')")
        self._ray = ray
        self._simulate = simulate
        self._task = ray.remote(num_cpus=1, max_retries=max_retries)(_run_piece)

    @property
    def cpus(self) -> int:
        """CPUs of the connected Ray cluster."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def describe(self) -> str:
        """``Ray at ADDRESS, N CPUs`` for announcements."""
        return f"Ray at {self._ray.get_runtime_context().gcs_address}, {self.cpus} CPUs"

    def simulate_shards(
        self,
        shards: Sequence[Sequence[EpisodeSpec]],
        profile: CommandProfile,
        object_model: str,
        on_episodes: Callable[[int], Any],
    ) -> Iterator[tuple[int, list[EpisodeResult]]]:
        """Yield each shard's results once all its tasks are done; pending tasks are cancelled on exit."""
        ray = self._ray
        size = piece_size(sum(len(s) for s in shards), self.cpus, max((len(s) for s in shards), default=1))
        # Put the profile once: every task reads the same object instead of its own copy.
        profile_ref = ray.put(profile)
        pending: dict[Any, tuple[int, int, int]] = {}  # task -> (shard, first spec, number of specs)
        parts: dict[int, dict[int, list[EpisodeResult]]] = {}
        left = {}
        for k, specs in enumerate(shards):
            parts[k] = {}
            left[k] = math.ceil(len(specs) / size)
            if not specs:
                continue
            for a in range(0, len(specs), size):
                piece = list(specs[a : a + size])
                ref = self._task.remote(self._simulate, piece, profile_ref, object_model)
                pending[ref] = (k, a, len(piece))
        try:
            for k, specs in enumerate(shards):
                if not specs:
                    yield k, []
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=WAIT_S)
                for ref in ready:
                    k, a, n = pending.pop(ref)
                    parts[k][a] = ray.get(ref)  # a task's own error is raised here, with its traceback
                    on_episodes(n)
                    left[k] -= 1
                    if left[k] == 0:
                        yield k, [r for a in sorted(parts[k]) for r in parts[k].pop(a)]
        finally:
            for ref in pending:  # an error, an interrupt or a consumer that stopped: stop the rest
                ray.cancel(ref, force=True)


def _check_reachable(address: str) -> None:
    """Raise BackendError naming ``address`` unless a TCP connection to its ``host:port`` opens.

    ``ray.init`` itself keeps retrying an unreachable address for a minute or more.
    """
    hostport = address.removeprefix("ray://").removeprefix("http://").removeprefix("https://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return  # 'auto', 'local' or a form Ray knows better: ray.init's own error is rewrapped
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise BackendError(
            f"RAY_ADDRESS={address!r} is unreachable ({err}); expected the address of a running Ray head"
            " (`ray start --head` prints it), or unset RAY_ADDRESS to start a local Ray"
        ) from None


def import_ray():
    """The ``ray`` module; BackendError naming the extra ``grasp-belief[ray]`` where it is not installed."""
    try:
        import ray
    except ImportError as err:
        raise BackendError(
            f"--backend ray needs Ray, which is not installed here ({err});"
            f" install the extra: pip install '{RAY_EXTRA}'"
        ) from None
    return ray


def connect_ray(num_cpus: int | None = None) -> bool:
    """Join ``RAY_ADDRESS`` if set, else start a local Ray of ``num_cpus`` (default: every core).

    A Ray this process is already connected to is used as it is. Returns whether this call
    connected (and so whether the caller should shut it down). Raises BackendError naming
    the extra when Ray is not installed, or the address when it cannot be reached.
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    address = os.environ.get("RAY_ADDRESS")
    quiet = {"logging_level": logging.WARNING}  # no "Started a local Ray instance" banners
    if address:
        _check_reachable(address)
        try:
            ray.init(address=address, **quiet)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise BackendError(f"could not join the Ray cluster at RAY_ADDRESS={address!r}: {err}") from None
    else:
        ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, **quiet)
    return True


@contextmanager
def open_backend(name: str, workers: int | None = None) -> Iterator[ShardRunner | None]:
    """The backend named ``name`` for :func:`sim.dataset.generate`: None for ``local``, else a RayBackend.

    ``workers`` is the local thread count, or the CPUs of a local Ray this starts (a joined
    cluster has its own). A Ray this started is shut down on exit.
    """
    if name not in BACKENDS:
        raise BackendError(f"backend {name!r} unknown; expected one of {BACKENDS}")
    if name == "local":
        yield None
        return
    started = connect_ray(workers)
    try:
        yield RayBackend()
    finally:
        if started:
            import_ray().shutdown()


__all__ = [
    "BACKENDS",
    "MAX_RETRIES",
    "BackendError",
    "RayBackend",
    "ShardRunner",
    "connect_ray",
    "import_ray",
    "open_backend",
    "piece_size",
    "simulate_piece",
]

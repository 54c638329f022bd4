"""Long work is announced before it starts: what will run, how much of it, and about how long.

Every path that simulates a missing data set goes through :func:`sim.dataset.generate`,
and every training run through :func:`percept.train.train`; both call :func:`announce`
with an estimate from the measured rates below, and show a tqdm bar while they work.
Work estimated under :data:`LONG_WORK_S` is not announced (its progress bar is enough).
"""

from __future__ import annotations

import os
import sys

LONG_WORK_S = 60.0
"""Work estimated to take longer than this is announced before it starts."""

EPISODES_PER_S_PER_WORKER = 1.2
"""Simulated episodes per second and worker thread: about 2.4 episodes/s with the default two
workers on the project's 2-core development machine, measured over whole splits
(``grasp-belief generate``, Table 1 profile, 2.2 s episodes). Idle cores go faster, busy ones
slower; a faster machine with more cores divides the estimate further. An episode's time
grows with its steps (the 0.8 s `tap` profile ran at about 7 episodes/s)."""

RATE_STEPS = 2200
"""Steps of the episodes the rate above was measured on (Table 1's 2.2 s at 1 ms)."""

TRAIN_S_PER_EPISODE_EPOCH = 5.0e-3
"""Seconds of training per training episode and epoch on CPU: ``models/standard`` took 2,187 s
for 415 epochs of its 1,050 training episodes (plus validation) on 2 CPU cores
(``train.elapsed_s`` in its ``config.json``). A GPU is much faster."""


def simulation_seconds(episodes: int, workers: int | None = None, steps: int = RATE_STEPS) -> float:
    """Expected seconds to simulate ``episodes`` of ``steps`` steps with ``workers`` threads (default: every core)."""
    workers = min(workers or os.cpu_count() or 1, os.cpu_count() or 1)
    return episodes * (steps / RATE_STEPS) / (EPISODES_PER_S_PER_WORKER * max(1, workers))


def minutes(seconds: float) -> str:
    """``about 31 min`` (or seconds under two minutes)."""
    return f"about {seconds:.0f} s" if seconds < 120 else f"about {seconds / 60:.0f} min"


def announce(what: str, seconds: float, how: str, skip: str | None = None) -> bool:
    """Print ``what`` will run and its estimate (to stderr) when it exceeds :data:`LONG_WORK_S`.

    ``how`` says where the estimate comes from; ``skip`` how to avoid or shorten the work.
    Returns whether it printed.
    """
    if seconds <= LONG_WORK_S:
        return False
    text = f"{what}: {minutes(seconds)} ({how})."
    if skip:
        text += f" {skip}"
    print(text, file=sys.stderr, flush=True)
    return True

"""Estimator speed, measured side by side in one run.

- streaming latency: the ``StreamingEstimator`` push that completes a chunk (batch 1, one
  thread; the 0.3 ms goal), any other push, and a whole chunk's pushes against the 50 ms
  the chunk spans (the real-time bound); the raw torch LSTM step, for reference; for a
  checkpoint with a familiarity (shift score and epistemic term), the same pushes with it,
  side by side;
- training throughput: sequences (episodes of 44 chunks) per second of a full optimiser
  step at batch 64, on all threads.

    python benchmarks/bench_percept.py [--model models/standard] [--hidden 256] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from percept.checkpoint import load_checkpoint
from percept.ensemble import Ensemble
from percept.familiarity import Familiarity
from percept.losses import nll_ce
from percept.model import Estimator, EstimatorConfig
from percept.streaming import StreamingEstimator


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def streaming_latency(
    model: Estimator, chunks: int = 44, episodes: int = 20, familiarity: Familiarity | None = None
) -> dict[str, float]:
    """Median seconds of the push that emits a belief, of the other pushes, of a whole chunk.

    The input product is accumulated as samples arrive, so the chunk-completing push (the
    latency from a chunk's last sample to its belief) is the figure against the goal; the
    whole chunk's work (its 50 pushes together) is the load on the 50 ms it spans.
    """
    torch.set_num_threads(1)
    threadpool_limits(1)  # NumPy's BLAS too
    est = StreamingEstimator(model, familiarity=familiarity)
    k = model.config.chunk
    obs = _observations(model, chunks)
    completing, others, whole = [], [], []
    for _ in range(episodes):
        est.reset()
        spent = 0.0
        for i, y in enumerate(obs):
            t0 = time.perf_counter()
            est.push(y)
            dt = time.perf_counter() - t0
            spent += dt
            if (i + 1) % k == 0:
                completing.append(dt)
                whole.append(spent)
                spent = 0.0
            else:
                others.append(dt)
    med = statistics.median
    return {"completing": med(completing), "other": med(others), "chunk": med(whole)}


def reference_steps(model: Estimator) -> dict[str, float]:
    """Median seconds of one chunk step done at once: NumPy's (W_ih x when the chunk completes), raw torch's."""
    torch.set_num_threads(1)
    threadpool_limits(1)
    est = StreamingEstimator(model)
    k = model.config.chunk
    obs = _observations(model, 1)
    one_shot = float("nan")
    if est._numpy is not None:  # every member
        hs = [np.zeros(step.hidden, np.float32) for step in est._numpy]
        one_shot = _median_time(
            lambda: [step(obs[:k].reshape(-1), h, h, 0) for step, h in zip(est._numpy, hs, strict=True)], 500
        )
    x = torch.from_numpy(obs[:k].reshape(1, 1, -1))
    with torch.no_grad():
        raw = _median_time(lambda: model(x, None, start=0), 500)
    return {"one_shot": one_shot, "raw": raw}


def _observations(model: Estimator, chunks: int) -> np.ndarray:
    return np.random.default_rng(0).normal(size=(chunks * model.config.chunk, 33)).astype(np.float32)


def _median_rounds(rounds: list[dict[str, float]]) -> dict[str, float]:
    """Each figure's median over rounds of :func:`streaming_latency`."""
    return {key: statistics.median(r[key] for r in rounds) for key in rounds[0]}


def _range_ms(rounds: list[dict[str, float]], key: str) -> str:
    """The rounds' least and largest ``key``, in ms."""
    values = [r[key] * 1e3 for r in rounds]
    return f"{min(values):.3f}-{max(values):.3f}"


def training_rate(config: EstimatorConfig, batch: int = 64, steps: int = 8) -> float:
    """Sequences per second of forward + backward + Adam at ``batch``, all threads."""
    torch.set_num_threads(torch.get_num_threads())
    model = Estimator(config).train()
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    x = torch.randn(batch, config.max_chunks, config.input_dim)
    k, s = torch.rand(batch, config.max_chunks) * 200, torch.randint(0, 3, (batch, config.max_chunks))

    def step():
        mu, lv, z, _ = model(x)
        loss = nll_ce(k, s, mu, lv, z)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    return batch / _median_time(step, steps)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=Path("models/standard"))
    p.add_argument("--hidden", type=int, default=None, help="time a fresh model of this size instead")
    p.add_argument("--rounds", type=int, default=5, help="rounds of the streaming figures (median over rounds)")
    args = p.parse_args()
    threads = torch.get_num_threads()
    if args.hidden is None and (args.model / "weights.pt").exists():
        model, _ = load_checkpoint(args.model)
        label = str(args.model)
    else:
        model = Estimator(EstimatorConfig(hidden=args.hidden or 256)).eval()
        label = f"fresh model, hidden {model.config.hidden}"
    n_params = sum(p.numel() for p in model.parameters())
    # an ensemble's members train one at a time: the rate is one member's
    rate = training_rate(model.config.members[0] if isinstance(model, Ensemble) else model.config)
    torch.set_num_threads(threads)
    fam = Familiarity.load(args.model) if args.hidden is None else None
    # Rounds alternate the pushes with and without the familiarity, so a phase of the
    # machine's load falls on both; each figure is the median of the rounds' medians.
    plain, with_fam = [], []
    for _ in range(args.rounds):
        plain.append(streaming_latency(model, episodes=4))
        if fam is not None:
            with_fam.append(streaming_latency(model, episodes=4, familiarity=fam))
    lat = _median_rounds(plain) | reference_steps(model)
    lat_fam = _median_rounds(with_fam) if fam is not None else None
    print(f"{label}: {n_params / 1e6:.2f} M parameters, chunk K={model.config.chunk}, torch {torch.__version__}")
    print(
        f"  streaming, chunk-completing push (batch 1)  {lat['completing'] * 1e3:7.3f} ms   (goal <= 0.3 ms;"
        f" rounds {_range_ms(plain, 'completing')})"
    )
    print(f"  streaming, any other push                   {lat['other'] * 1e6:7.1f} us")
    print(
        f"  streaming, one whole chunk ({model.config.chunk} pushes)       {lat['chunk'] * 1e3:7.3f} ms"
        f"   (real-time bound {model.config.chunk:g} ms: {model.config.chunk * 1e-3 / lat['chunk']:,.0f}x faster)"
    )
    print(
        f"  NumPy step, W_ih x at once (batch 1)        {lat['one_shot'] * 1e3:7.3f} ms"
        f"   ({lat['one_shot'] / lat['completing']:.1f}x the chunk-completing push)"
    )
    print(f"  raw torch LSTM + heads step (batch 1)       {lat['raw'] * 1e3:7.3f} ms")
    if lat_fam is not None:
        print(
            f"  with the familiarity ({len(fam.reference)} references):"
            f" chunk-completing push {lat_fam['completing'] * 1e3:.3f} ms"
            f" (rounds {_range_ms(with_fam, 'completing')})"
            f" ({lat_fam['completing'] / lat['completing']:.2f}x), other push {lat_fam['other'] * 1e6:.1f} us"
            f" ({lat_fam['other'] / lat['other']:.2f}x), whole chunk {lat_fam['chunk'] * 1e3:.3f} ms"
        )
    print(
        f"  training, batch 64, {threads} threads          {rate:7.1f} sequences/s"
        f"  ({1050 / rate:.1f} s per epoch of 1,050 episodes)"
    )


if __name__ == "__main__":
    main()

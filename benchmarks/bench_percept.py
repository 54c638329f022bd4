"""Estimator speed, measured side by side in one run.

- streaming latency per chunk: one ``StreamingEstimator`` chunk step (batch 1, one
  thread), median over many chunks, against the 50 ms a chunk spans (the real-time bound)
  and the 0.3 ms goal; the raw LSTM step alone, for reference;
- training throughput: sequences (episodes of 44 chunks) per second of a full optimiser
  step at batch 64, on all threads.

    python benchmarks/bench_percept.py [--model models/standard] [--hidden 256]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from percept.checkpoint import load_checkpoint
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


def streaming_latency(model: Estimator, chunks: int = 44, episodes: int = 20) -> tuple[float, float]:
    """Median seconds per emitted belief (push of the chunk's last sample) and per raw LSTM step."""
    torch.set_num_threads(1)
    est = StreamingEstimator(model)
    k = model.config.chunk
    obs = np.random.default_rng(0).normal(size=(chunks * k, 33)).astype(np.float32)
    per_chunk = []
    for _ in range(episodes):
        est.reset()
        for i, y in enumerate(obs):
            t0 = time.perf_counter()
            est.push(y)
            if (i + 1) % k == 0:
                per_chunk.append(time.perf_counter() - t0)
    x = torch.from_numpy(obs[:k].reshape(1, 1, -1))
    state = None
    with torch.no_grad():
        raw = _median_time(lambda: model(x, state, start=0), 500)
    return statistics.median(per_chunk), raw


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
    args = p.parse_args()
    threads = torch.get_num_threads()
    if args.hidden is None and (args.model / "weights.pt").exists():
        model, _ = load_checkpoint(args.model)
        label = str(args.model)
    else:
        model = Estimator(EstimatorConfig(hidden=args.hidden or 256)).eval()
        label = f"fresh model, hidden {model.config.hidden}"
    n_params = sum(p.numel() for p in model.parameters())
    rate = training_rate(model.config)
    torch.set_num_threads(threads)
    per_chunk, raw = streaming_latency(model)
    print(f"{label}: {n_params / 1e6:.2f} M parameters, chunk K={model.config.chunk}, torch {torch.__version__}")
    print(
        f"  streaming, per chunk (batch 1, 1 thread)   {per_chunk * 1e3:7.3f} ms   (goal <= 0.3 ms;"
        f" real-time bound {model.config.chunk:g} ms: {model.config.chunk * 1e-3 / per_chunk:,.0f}x faster)"
    )
    print(f"  raw LSTM + heads step (batch 1, 1 thread)  {raw * 1e3:7.3f} ms")
    print(
        f"  training, batch 64, {threads} threads          {rate:7.1f} sequences/s"
        f"  ({1050 / rate:.1f} s per epoch of 1,050 episodes)"
    )


if __name__ == "__main__":
    main()

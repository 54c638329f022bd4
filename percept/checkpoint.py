"""Checkpoints: ``weights.pt`` (a plain state_dict) + ``config.json``, written atomically.

``config.json`` holds the architecture, the training prior and whatever else training
records (data-set fingerprint, recipe). Loading uses ``torch.load(weights_only=True)``
and refuses weights that do not match their config.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from percept.ensemble import Ensemble, EnsembleConfig, is_ensemble_config
from percept.model import Estimator, EstimatorConfig

FORMAT_VERSION = 1
WEIGHTS = "weights.pt"
CONFIG = "config.json"


def _atomic_write_bytes(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def save_checkpoint(folder: Path, model: Estimator | Ensemble, meta: dict | None = None) -> Path:
    """Write ``model`` and ``meta`` (JSON-serialisable) into ``folder``; return the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    doc = {"format_version": FORMAT_VERSION, "model": model.config.to_dict(), **(meta or {})}
    text = json.dumps(doc, indent=2, sort_keys=True) + "\n"
    _atomic_write_bytes(folder / WEIGHTS, lambda p: torch.save(state, p))
    _atomic_write_bytes(folder / CONFIG, lambda p: p.write_text(text))
    return folder


def load_checkpoint(folder: Path, device: str | torch.device = "cpu") -> tuple[Estimator | Ensemble, dict]:
    """Load an estimator (or an ensemble of them) and its metadata; refuse a config that does not fit the weights."""
    folder = Path(folder)
    for name in (CONFIG, WEIGHTS):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder / name} is missing; not a grasp-belief checkpoint")
    doc = json.loads((folder / CONFIG).read_text())
    if doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{folder}: checkpoint format {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    if is_ensemble_config(doc["model"]):
        model = Ensemble(EnsembleConfig.from_dict(doc["model"]))
    else:
        model = Estimator(EstimatorConfig.from_dict(doc["model"]))
    state = torch.load(folder / WEIGHTS, map_location="cpu", weights_only=True)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise ValueError(f"{folder}: weights do not match config {doc['model']}: {' '.join(first[:3])}") from None
    return model.to(device).eval(), doc

"""Checkpoints: ``weights.pt`` (a plain state_dict) + ``config.json``, written atomically.

``config.json`` holds the architecture, the training prior and whatever else training
records (data-set fingerprint, recipe), and the SHA-256 of ``weights.pt``: torch does not
check its archive's CRCs, so a flipped bit in a tensor would otherwise load. Loading uses
``torch.load(weights_only=True)`` and refuses weights that do not match their config.
Whatever is wrong with a checkpoint's files (cut short, empty, invalid JSON, a pickle
payload, another model's weights) raises :class:`CheckpointError` naming the file; a
missing file, FileNotFoundError.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zipfile
from pathlib import Path

import torch

from percept.ensemble import Ensemble, EnsembleConfig, is_ensemble_config
from percept.model import Estimator, EstimatorConfig
from sim.files import atomic_write, describe_head, file_head

FORMAT_VERSION = 1
WEIGHTS = "weights.pt"
CONFIG = "config.json"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used: names the file, what was expected and what was found."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def save_checkpoint(folder: Path, model: Estimator | Ensemble, meta: dict | None = None) -> Path:
    """Write ``model`` and ``meta`` (JSON-serialisable) into ``folder``; return the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    atomic_write(folder / WEIGHTS, lambda p: torch.save(state, p))
    # The hash goes last: metadata copied from an older checkpoint carries that one's.
    doc = {
        "format_version": FORMAT_VERSION,
        "model": model.config.to_dict(),
        **(meta or {}),
        "weights_sha256": _sha256(folder / WEIGHTS),
    }
    text = json.dumps(doc, indent=2, sort_keys=True) + "\n"
    atomic_write(folder / CONFIG, lambda p: p.write_text(text))
    return folder


def load_checkpoint(folder: Path, device: str | torch.device = "cpu") -> tuple[Estimator | Ensemble, dict]:
    """Load an estimator (or an ensemble of them) and its metadata; refuse a config that does not fit the weights.

    Raises FileNotFoundError if the folder or one of its two files is missing, and
    :class:`CheckpointError` for anything else wrong with them.
    """
    folder = Path(folder)
    if folder.is_file():
        raise CheckpointError(folder, f"expected a checkpoint folder (with {CONFIG} and {WEIGHTS}), found a file")
    for name in (CONFIG, WEIGHTS):
        if not (folder / name).exists():
            raise FileNotFoundError(f"{folder / name} is missing; not a grasp-belief checkpoint")
        if not (folder / name).is_file():
            raise CheckpointError(folder / name, "expected a file, found a directory")
    doc = read_config(folder)
    try:
        if is_ensemble_config(doc["model"]):
            model = Ensemble(EnsembleConfig.from_dict(doc["model"]))
        else:
            model = Estimator(EstimatorConfig.from_dict(doc["model"]))
    except (ValueError, TypeError, KeyError, AttributeError, RuntimeError, MemoryError) as err:
        # RuntimeError, MemoryError: sizes too large to build
        raise CheckpointError(folder / CONFIG, f"'model' is not a valid estimator config ({err})") from None
    state = _read_weights(folder / WEIGHTS)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise CheckpointError(folder, f"weights do not match config {doc['model']}: {' '.join(first[:3])}") from None
    # Last: weights that load but are not the bytes saved (a flipped bit inside a tensor).
    recorded = doc.get("weights_sha256")
    if recorded is not None and recorded != _sha256(folder / WEIGHTS):  # checkpoints before the hash have none
        raise CheckpointError(
            folder / WEIGHTS,
            f"expected the weights {CONFIG} records (sha256 {str(recorded)[:12]}...), found other bytes"
            " (damaged, or replaced without its config)",
        )
    return model.to(device).eval(), doc


def read_config(folder: Path) -> dict:
    """A checkpoint's ``config.json``: a JSON object of this format with a ``model`` object."""
    path = Path(folder) / CONFIG
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CheckpointError(path, f"expected JSON text, found {describe_head(file_head(path))}") from None
    except IsADirectoryError:
        raise CheckpointError(path, "expected a file, found a directory") from None
    if not text.strip():
        raise CheckpointError(path, "expected a JSON object, found an empty file")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as err:  # JSONDecodeError, a number too long to convert, deep nesting
        raise CheckpointError(path, f"expected a JSON object, found invalid JSON ({err})") from None
    if not isinstance(doc, dict):
        raise CheckpointError(path, f"expected a JSON object, found a JSON {type(doc).__name__}")
    if doc.get("format_version") != FORMAT_VERSION or isinstance(doc.get("format_version"), bool):
        raise CheckpointError(path, f"checkpoint format {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    if not isinstance(doc.get("model"), dict):
        found = "no 'model' entry" if "model" not in doc else f"a {type(doc['model']).__name__}"
        raise CheckpointError(path, f"expected a 'model' object (the architecture), found {found}")
    return doc


def checkpoint_profile(meta: dict) -> str:
    """The probe profile a checkpoint was trained on (``data.profile``; Table 1's when not recorded)."""
    from sim.profiles import TABLE1

    return str((meta.get("data") or {}).get("profile", TABLE1.name))


def training_profile(meta: dict):
    """The :class:`sim.profiles.CommandProfile` a checkpoint's grasps were made with (to load data of)."""
    from sim.profiles import get_profile

    return get_profile(checkpoint_profile(meta))


def check_profile(meta: dict, data_profile: str, where: Path | str) -> None:
    """Refuse to feed a checkpoint grasps made with another probe profile than its own."""
    own = checkpoint_profile(meta)
    if data_profile != own:
        raise CheckpointError(
            where,
            f"was trained on grasps with probe profile {own!r}; the data were made with {data_profile!r}"
            f" (simulate them with `--profile {own}`)",
        )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_weights(path: Path) -> dict[str, torch.Tensor]:
    """``weights.pt`` as a state_dict of tensors, loaded weights-only (no code is ever unpickled)."""
    expected = "a state_dict written by torch.save"
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        # torch's own text suggests weights_only=False, which would run the payload: not repeated.
        raise CheckpointError(
            path, f"expected {expected}, found objects a weights-only load refuses (a pickle payload); not loaded"
        ) from None
    except (RuntimeError, EOFError, ValueError, OSError, KeyError, TypeError, zipfile.BadZipFile) as err:
        try:
            found = describe_head(file_head(path))
        except OSError:
            found = "an unreadable file"
        text = str(err).strip().splitlines()[0][:160] if str(err).strip() else type(err).__name__
        if found == "a zip archive":
            found = "a damaged or cut-short torch archive"
        raise CheckpointError(path, f"expected {expected}, found {found} ({text})") from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(path, f"expected {expected} (names to tensors), found a {type(state).__name__}")
    return state

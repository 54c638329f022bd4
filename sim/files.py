"""Files on disk: the error of a damaged data file, a strict .npz reader, atomic-write temp files.

:class:`DataFileError` is what every reader of data files (data sets, users' logs) raises
for a file it cannot use, whatever the library underneath raised (``BadZipFile``,
``EOFError``, numpy's "pickled data", a JSON parser position): it names the file, what was
expected and what was found. It is a ``ValueError``, so callers that catch those keep
working. A missing file stays a ``FileNotFoundError``.

Atomic writes go to a hidden ``.{name}.tmp{PID}`` (optionally with a suffix) beside the
target and are renamed over it; :func:`temp_path` names one and first removes the stale
ones a killed writer left in the folder (:func:`remove_stale_temps`).
"""

from __future__ import annotations

import os
import re
import struct
import time
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a local file header; the end record of an empty archive
STALE_AGE_S = 24 * 3600.0
"""A temp file untouched this long is stale even if a process with its PID is alive (PIDs are reused)."""
DEAD_WRITER_GRACE_S = 60.0
"""A temp file whose PID is not alive here is only removed once untouched this long (a writer on
another machine sharing the folder has a PID that means nothing here)."""
_TEMP_NAME = re.compile(r"^\..+\.tmp(\d+)(\.[A-Za-z0-9]+)?$")

# What numpy, zipfile and zlib raise on a damaged archive (FileNotFoundError is handled first).
_DAMAGED = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    TypeError,
    NotImplementedError,
    MemoryError,
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    struct.error,
)


class DataFileError(ValueError):
    """A data file (data set, log) that cannot be used: names the file and what is wrong with it."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def describe_head(head: bytes) -> str:
    """What a file whose first bytes are ``head`` looks like, in a few words."""
    if not head:
        return "an empty file"
    if head.startswith(ZIP_MAGIC):
        return "a zip archive"
    if head.startswith(b"\x93NUMPY"):
        return "a single .npy array"
    if head[:1] == b"\x80":
        return "a Python pickle"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = "\x00"  # not text: described as binary below
    if any(not (c.isprintable() or c in "\t\r\n") for c in text):
        return f"binary data starting {head[:8].hex(' ')}"
    first = text.strip().splitlines()[0][:40] if text.strip() else ""
    return f"text ({first!r})" if first else "whitespace"


def file_head(path: Path, n: int = 64) -> bytes:
    """The first ``n`` bytes of a file."""
    with Path(path).open("rb") as fh:
        return fh.read(n)


def check_file(path: Path, error: type[ValueError] = DataFileError, what: str = "a file") -> Path:
    """``path`` if it is a readable file; FileNotFoundError if missing, ``error`` if it is a folder."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if path.is_dir():
        raise error(path, f"expected {what}, found a directory")
    return path


def read_npz(path: Path, error: type[ValueError] = DataFileError, what: str = "an .npz data file") -> dict:
    """Every array of an uncompressed or deflated ``.npz``, read without pickle.

    Raises ``error(path, problem)`` for anything but a zip of ``.npy`` arrays (empty, cut
    short, bit-flipped, text, a pickle, an object array), FileNotFoundError if it is missing.
    """
    path = check_file(path, error, what)
    try:
        head = file_head(path)
    except OSError as err:
        raise error(path, f"expected {what}, could not read it ({type(err).__name__}: {err})") from None
    if not head.startswith(ZIP_MAGIC):
        raise error(path, f"expected {what}, a zip archive of .npy arrays; found {describe_head(head)}")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {}
            for name in z.files:
                value = z[name]
                if not isinstance(value, np.ndarray):  # a zip member that is not a .npy
                    raise error(path, f"expected {what}, found a zip member {name!r} that is not a .npy array")
                arrays[name] = value
    except error:
        raise
    except FileNotFoundError:
        raise
    except _DAMAGED as err:
        text = str(err).splitlines()[0][:200] if str(err) else ""
        if "pickled" in text or "Object arrays" in text:
            found = "an object array (pickled data, which is never loaded)"
        else:
            found = f"a damaged or cut-short archive ({type(err).__name__}{': ' + text if text else ''})"
        raise error(path, f"expected {what}, found {found}") from None
    return arrays


def archive_intact(path: Path, crc: bool = False) -> bool:
    """Whether ``path`` is a whole zip archive: its directory readable, every member inside the file.

    That finds a file cut short (a killed copy, a full disk) without reading it; ``crc``
    also checks every member's CRC, which reads the whole file.
    """
    try:
        if not file_head(path, 4).startswith(ZIP_MAGIC):
            return False
        size = Path(path).stat().st_size
        with zipfile.ZipFile(path) as zf:
            if any(info.header_offset + info.compress_size > size for info in zf.infolist()):
                return False
            return zf.testzip() is None if crc else True
    except _DAMAGED:
        return False


def temp_path(path: Path, suffix: str = "") -> Path:
    """The hidden temp file an atomic write of ``path`` goes through; stale ones are removed first."""
    path = Path(path)
    remove_stale_temps(path.parent)
    return path.with_name(f".{path.name}.tmp{os.getpid()}{suffix}")


def atomic_write(path: Path, write: Callable[[Path], object], suffix: str = "") -> Path:
    """Write ``path`` atomically: ``write(temp)`` into a hidden temp file beside it, then a rename.

    ``suffix`` ends the temp file's name (a figure's ``.png``: savefig reads the format off it).
    The folder is created if missing; a failed write leaves no temp file and the old ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path, suffix)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """Write a text file atomically (:func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def save_figure_atomic(fig: object, path: Path, **savefig: object) -> Path:
    """Save a matplotlib figure atomically (:func:`atomic_write`; the format from ``path``'s suffix)."""
    path = Path(path)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, **savefig), suffix=path.suffix)


def remove_stale_temps(folder: Path, now: float | None = None) -> list[Path]:
    """Remove the ``.NAME.tmpPID[.ext]`` files killed writers left in ``folder``; return them.

    Only files of that pattern go, and only if their PID is not a live process here and they
    are untouched for :data:`DEAD_WRITER_GRACE_S`, or untouched for :data:`STALE_AGE_S`
    whatever the PID: a concurrent writer's file (live PID, being written) is kept.
    """
    now = time.time() if now is None else now
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed  # no folder yet: nothing to clean
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if match is None or not entry.is_file(follow_symlinks=False):
            continue
        try:
            age = now - entry.stat(follow_symlinks=False).st_mtime
        except OSError:
            continue  # gone already (its writer renamed it)
        pid = int(match.group(1))
        if age > STALE_AGE_S or (age > DEAD_WRITER_GRACE_S and not pid_alive(pid)):
            try:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
            except OSError:
                pass  # renamed or removed meanwhile
    return removed


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists on this machine (ours, or another user's)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False  # no such process (an overflowing PID cannot be one)
    except PermissionError:
        return True  # it exists but belongs to someone else: keep its file
    return True

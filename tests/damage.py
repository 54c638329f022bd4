"""Damaged versions of a valid file, for the readers' fuzz tables (test helpers)."""

import io
import pickle
import struct
import zipfile

import numpy as np


class Payload:
    """A pickle that would call ``print`` if it were ever unpickled unsafely."""

    def __reduce__(self):
        return (print, ("PAYLOAD RAN",))


def npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def zip_with(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def flip(data: bytes, at: int) -> bytes:
    """``data`` with every bit of the byte at ``at`` (negative: from the end) inverted."""
    b = bytearray(data)
    b[at] ^= 0xFF
    return bytes(b)


def first_member_offset(data: bytes) -> int:
    """Where a zip's first member's data starts (after its local header); 40 if ``data`` is no zip."""
    if not data.startswith(b"PK\x03\x04"):
        return 40
    name_len, extra_len = struct.unpack("<HH", data[26:30])
    return 30 + name_len + extra_len


def byte_damage(valid: bytes) -> dict[str, bytes]:
    """Damage that keeps no structure: empty, cut short, bit-flipped, another kind of file.

    Every entry must be refused: a flipped byte is one that something checks (a signature,
    a header, a checksum), not one inside a field a zip reader ignores.
    """
    return {
        "empty": b"",
        "one byte": valid[:1],
        "truncated to half": valid[: len(valid) // 2],
        "truncated by 10 bytes": valid[:-10],
        "first byte flipped": flip(valid, 0),
        "first member's first byte flipped": flip(valid, first_member_offset(valid)),
        "middle byte flipped": flip(valid, len(valid) // 2),
        "byte 30 from the end flipped": flip(valid, -30),
        "text": b"obs,stiffness\n1,2\n",
        "pickle": pickle.dumps({"obs": [1.0, 2.0]}),
        "pickle payload": pickle.dumps(Payload()),
        "zeros": bytes(len(valid)),
    }


def npz_damage(valid: bytes) -> dict[str, bytes]:
    """:func:`byte_damage` plus archives of the wrong kind: a lone .npy, an object array, a non-.npy member."""
    obj = io.BytesIO()
    np.savez(obj, obs=np.array([{"a": 1}], dtype=object), metadata=np.array([None], dtype=object))
    return byte_damage(valid) | {
        "a lone .npy": npy_bytes(np.zeros((3, 33), np.float32)),
        "object arrays (pickled)": obj.getvalue(),
        "a zip of text members": zip_with({"obs.npy": b"not an array", "metadata.npy": b"{}"}),
        "a zip without .npy names": zip_with({"readme.txt": b"hello"}),
        "an empty zip": zip_with({}),
    }

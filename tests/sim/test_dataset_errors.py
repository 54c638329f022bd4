"""Damaged data sets and logs: every reader raises DataFileError naming the file, never a library's error."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from percept.user_data import read_log
from sim import files as sim_files
from sim.dataset import _metadata, read_dataset, write_npz
from sim.files import DataFileError
from sim.profiles import TABLE1
from sim.splits import get_split
from tests.damage import flip, npz_damage

STEPS = 10  # a data set's metadata gives its steps: tiny files read like real ones


def tiny_arrays(n: int = 2) -> dict[str, np.ndarray]:
    """A valid data set of ``n`` iid episodes of ``STEPS`` steps (zeros), without simulating."""
    meta = _metadata(get_split("iid"), n, 0, "shell", TABLE1) | {"steps": STEPS}
    return {
        "obs": np.zeros((n, STEPS, 33), np.float32),
        "stiffness": np.full(n, 50.0),
        "shape": np.zeros(n, np.int8),
        "scale": np.ones(n),
        "pose_dpos": np.zeros((n, 3)),
        "pose_rotvec": np.zeros((n, 3)),
        "seed": np.arange(n, dtype=np.uint64),
        "index": np.arange(n, dtype=np.int32),
        "metadata": np.array(json.dumps(meta, sort_keys=True)),
    }


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "iid.first2.npz"
    write_npz(path, tiny_arrays())
    assert len(read_dataset(path)) == 2
    return path.read_bytes()


def _meta(**changes) -> np.ndarray:
    meta = json.loads(str(tiny_arrays()["metadata"])) | changes
    return np.array(json.dumps(meta))


SCHEMA_DAMAGE = {
    "no metadata": {"metadata": None},
    "metadata not JSON": {"metadata": np.array("{not json")},
    "metadata a JSON list": {"metadata": np.array("[1, 2]")},
    "metadata a float array": {"metadata": np.zeros(3)},
    "metadata without episodes": {"metadata": _meta(episodes=None)},
    "episodes a string": {"metadata": _meta(episodes="2")},
    "episodes negative": {"metadata": _meta(episodes=-1)},
    "split not an object": {"metadata": _meta(split="iid")},
    "schema version true": {"metadata": _meta(schema_version=True)},
    "no obs": {"obs": None},
    "obs float64": {"obs": np.zeros((2, STEPS, 33))},
    "obs of strings": {"obs": np.full((2, STEPS, 33), "x")},
    "stiffness 1 short": {"stiffness": np.full(1, 50.0)},
    "seed signed": {"seed": np.arange(2, dtype=np.int64)},
}


@pytest.mark.parametrize("kind", sorted(npz_damage(b"x" * 200)))
def test_a_damaged_data_set_is_a_data_file_error(kind, valid, tmp_path):
    path = tmp_path / "iid.first2.npz"
    path.write_bytes(npz_damage(valid)[kind])
    with pytest.raises(DataFileError) as info:
        read_dataset(path)
    assert str(path) in str(info.value) and info.value.path == path
    assert "PAYLOAD RAN" not in str(info.value)


@pytest.mark.parametrize("kind", sorted(SCHEMA_DAMAGE))
def test_a_data_set_of_another_schema_is_a_data_file_error(kind, tmp_path):
    arrays = tiny_arrays()
    for name, value in SCHEMA_DAMAGE[kind].items():
        if value is None:
            del arrays[name]
        else:
            arrays[name] = value
    path = tmp_path / "bad.npz"
    write_npz(path, arrays)
    with pytest.raises(DataFileError, match=str(path)):
        read_dataset(path)


def test_a_folder_or_a_missing_file_is_named(tmp_path):
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(DataFileError, match="found a directory"):
        read_dataset(tmp_path / "dir.npz")
    with pytest.raises(FileNotFoundError, match="none.npz"):
        read_dataset(tmp_path / "none.npz")


def test_a_text_file_named_npz_is_called_text_not_pickled(tmp_path):
    path = tmp_path / "log.npz"
    path.write_text("q_ffj1,q_ffj2\n0.1,0.2\n")
    for read in (read_dataset, read_log):
        with pytest.raises(DataFileError, match=r"found text \('q_ffj1,q_ffj2'\)") as info:
            read(path)
        assert "pickled" not in str(info.value)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=600))
def test_random_bytes_are_never_read_as_a_data_set(data, tmp_path):
    path = tmp_path / "fuzz.npz"
    path.write_bytes(data)
    with pytest.raises(DataFileError, match="fuzz.npz"):
        read_dataset(path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(at=st.integers(0, 10**6), value=st.integers(0, 255))
def test_a_changed_byte_is_read_or_refused_never_a_library_error(at, value, valid, tmp_path):
    data = bytearray(valid)
    data[at % len(data)] = value
    path = tmp_path / "mutated.npz"
    path.write_bytes(bytes(data))
    try:
        ds = read_dataset(path)
    except DataFileError as err:
        assert "mutated.npz" in str(err)
    else:
        assert len(ds) == 2  # a changed value inside an array can still be a valid file


# --- users' logs ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def valid_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "log.npz"
    write_npz(path, {"obs": np.zeros((30, 33), np.float32)})
    return path.read_bytes()


@pytest.mark.parametrize("kind", sorted(npz_damage(b"x" * 200)))
def test_a_damaged_npz_log_is_a_data_file_error(kind, valid_log, tmp_path):
    path = tmp_path / "log.npz"
    path.write_bytes(npz_damage(valid_log)[kind])
    with pytest.raises(DataFileError) as info:
        read_log(path)
    assert str(path) in str(info.value)


CSV_DAMAGE = {
    "empty": b"",
    "binary": bytes(range(256)),
    "NUL bytes": b"q_ffj1\x00,x\n1,2\n",
    "latin-1 header": "q_ffj1,\xe9\n".encode("latin-1"),
    "header only of other names": b"a,b,c\n1,2,3\n",
}


@pytest.mark.parametrize("kind", sorted(CSV_DAMAGE))
def test_a_damaged_csv_log_is_a_data_file_error(kind, tmp_path):
    path = tmp_path / "log.csv"
    path.write_bytes(CSV_DAMAGE[kind])
    with pytest.raises(DataFileError, match="log.csv"):
        read_log(path)


@pytest.mark.parametrize(
    ("obs", "fragment"),
    [
        (np.zeros((0, 33), np.float32), r"shape \(T, 33\)"),
        (np.zeros((4, 33), np.complex64), "must hold numbers"),
        (np.full((4, 33), "1.0"), "must hold numbers"),
    ],
)
def test_an_npz_log_of_the_wrong_kind_names_it(obs, fragment, tmp_path):
    write_npz(tmp_path / "log.npz", {"obs": obs})
    with pytest.raises(DataFileError, match=fragment):
        read_log(tmp_path / "log.npz")


# --- stale temp files of killed writes ------------------------------------------------------


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _age(path, seconds):
    t = time.time() - seconds
    os.utime(path, (t, t))


@pytest.mark.parametrize("module", ["sim", "decide"])
def test_stale_temps_of_killed_writes_are_removed_and_live_ones_kept(module, tmp_path):
    import decide.files

    files = {"sim": sim_files, "decide": decide.files}[module]
    dead, alive = _dead_pid(), os.getpid()
    stale = [tmp_path / f".iid.npz.tmp{dead}", tmp_path / f".bank.npz.tmp{dead}.npz", tmp_path / f".x.json.tmp{dead}"]
    fresh_dead = tmp_path / f".other.npz.tmp{dead}"  # a writer elsewhere may share the folder: grace period
    live = tmp_path / f".iid.npz.tmp{alive}"  # a concurrent writer, still writing
    ancient_live = tmp_path / f".old.npz.tmp{alive}"  # untouched for days: its PID was reused
    others = [tmp_path / "iid.npz", tmp_path / ".hidden", tmp_path / "a.tmp123", tmp_path / ".a.tmpx"]
    for p in [*stale, fresh_dead, live, ancient_live, *others]:
        p.write_bytes(b"partial")
    for p in [*stale, live, *others]:
        _age(p, 3600)
    _age(ancient_live, 3 * 86400)
    removed = files.remove_stale_temps(tmp_path)
    assert sorted(removed) == sorted([*stale, ancient_live])
    assert all(p.exists() for p in [fresh_dead, live, *others])


def test_the_next_write_to_a_folder_removes_its_stale_temps(tmp_path):
    from decide.bank import ProbeBank
    from tests.decide.banks import synthetic_bank

    dead = _dead_pid()
    left = [tmp_path / f".iid.npz.tmp{dead}", tmp_path / f".bank.json.tmp{dead}"]
    for p in left:
        p.write_bytes(b"PK\x03\x04 cut short")
        _age(p, 600)
    write_npz(tmp_path / "new.npz", {"obs": np.zeros((1, 33), np.float32)})
    assert not left[0].exists() and not left[1].exists()
    left[0].write_bytes(b"again")
    _age(left[0], 600)
    ProbeBank.save(synthetic_bank(n=3, probes=2), tmp_path / "b.json")
    assert not left[0].exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json", "new.npz"]


def test_a_flipped_byte_helper_changes_one_byte():
    assert flip(b"abc", 1) == b"a\x9dc"


# --- a damaged output file is treated as absent ----------------------------------------------


def test_archive_intact_finds_cut_short_files_cheaply_and_flipped_bytes_with_crc(valid, tmp_path):
    from sim.files import archive_intact

    path = tmp_path / "x.npz"
    path.write_bytes(valid)
    assert archive_intact(path) and archive_intact(path, crc=True)
    for kind in ("empty", "truncated to half", "truncated by 10 bytes", "text", "pickle"):
        path.write_bytes(npz_damage(valid)[kind])
        assert not archive_intact(path), kind
    path.write_bytes(flip(valid, len(valid) // 2))  # inside an array: only its CRC tells
    assert archive_intact(path) and not archive_intact(path, crc=True)


def test_load_split_regenerates_a_cut_short_file_with_a_warning(tmp_path, monkeypatch):
    import sim.dataset

    calls = []

    def fake_generate(name, *, data_dir, limit, **kw):  # stands in for the simulation
        calls.append((name, limit))
        write_npz(data_dir / f"{name}.first{limit}.npz", tiny_arrays())

    path = tmp_path / "iid.first2.npz"
    write_npz(path, tiny_arrays())
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(DataFileError, match="iid.first2.npz"):  # not asked to generate: refused, named
        sim.dataset.load_split("iid", tmp_path, 2)
    monkeypatch.setattr(sim.dataset, "generate", fake_generate)
    with pytest.warns(UserWarning, match="iid.first2.npz is damaged"):
        ds = sim.dataset.load_split("iid", tmp_path, 2, generate_missing=True)
    assert len(ds) == 2 and calls == [("iid", 2)]


def test_generate_simulates_a_damaged_target_again(tmp_path):
    from sim.dataset import generate

    path = tmp_path / "iid.first1.npz"
    path.write_bytes(b"PK\x03\x04 a copy that was killed")
    with pytest.warns(UserWarning, match="is damaged"):
        assert generate("iid", data_dir=tmp_path, limit=1, progress=False, workers=1) == path
    assert len(read_dataset(path)) == 1
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".iid")] == []  # no temp file left


def test_atomic_write_keeps_the_old_file_when_the_write_fails(tmp_path):
    from sim.files import atomic_write, write_text_atomic

    path = write_text_atomic(tmp_path / "sub" / "a.txt", "old")  # creates the folder
    assert path.read_text() == "old"

    def broken(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, broken)
    assert path.read_text() == "old"
    assert [p.name for p in path.parent.iterdir()] == ["a.txt"]  # no temp file left

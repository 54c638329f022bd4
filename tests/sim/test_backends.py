"""The Ray backend of the generator: same bytes as local, retries, resume, unstable reports, errors."""

import functools
import hashlib
import logging
import os
import sys
import time
from pathlib import Path

import pytest

import sim.dataset as dataset
from scenarios.cli import main
from sim.backends import RAY_EXTRA, BackendError, RayBackend, open_backend, piece_size, simulate_piece
from sim.dataset import generate
from sim.episode import EpisodeResult, UnstableEpisodeError

ray = pytest.importorskip("ray")
N = 3  # episodes: two shards of SHARD (2 + 1), three one-episode tasks on two CPUs
SHARD = 2


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    # address="local": a fresh Ray of two CPUs even where RAY_ADDRESS names a cluster.
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    # The tasks below run this module's helpers; the workers get them by value, not by import.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


@pytest.fixture(autouse=True)
def small_shards(monkeypatch):
    monkeypatch.setattr(dataset, "SHARD_EPISODES", SHARD)


@pytest.fixture(scope="module")
def local_file(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dataset, "SHARD_EPISODES", SHARD)
        return generate("iid", data_dir=tmp_path_factory.mktemp("local"), limit=N, progress=False)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _crash_once(marker: Path, specs, profile, object_model):
    """Kill this worker process the first time any task runs (exclusive create: exactly one dies)."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return simulate_piece(specs, profile, object_model)
    os._exit(1)


def _fail_last(seed: int, shard: str, specs, profile, object_model):
    """Raise for the episode with ``seed``, once the other shard is on disk (so the failure is mid-run)."""
    if any(s.seed == seed for s in specs):
        deadline = time.monotonic() + 60
        while not list(Path(shard).parent.glob(f".shards/*/{Path(shard).name}")) and time.monotonic() < deadline:
            time.sleep(0.05)
        raise RuntimeError(f"injected failure of episode seed {seed}")
    return simulate_piece(specs, profile, object_model)


def _recording(folder: Path, specs, profile, object_model):
    for s in specs:
        (folder / str(s.seed)).touch()
    return simulate_piece(specs, profile, object_model)


def _unstable_for(seed: int, specs, profile, object_model):
    """As MuJoCo reports an unstable episode: warnings and no observations, for the episode with ``seed``."""
    return [
        EpisodeResult(spec=s, obs=None, warnings={"mjWARN_BADQACC": 2}, finite=True)
        if s.seed == seed
        else simulate_piece([s], profile, object_model)[0]
        for s in specs
    ]


def test_ray_cli_run_gives_the_same_bytes_as_local(local_file, tmp_path, capsys):
    assert main(["generate", "--split", "iid", "--limit", str(N), "--backend", "ray", "--out", str(tmp_path)]) == 0
    assert _sha(tmp_path / local_file.name) == _sha(local_file)
    assert ray.is_initialized()  # a Ray it did not start is left running


def test_a_task_whose_worker_dies_is_retried(local_file, tmp_path):
    marker = tmp_path / "crashed"
    path = generate(
        "iid",
        data_dir=tmp_path / "data",
        limit=N,
        progress=False,
        backend=RayBackend(simulate=functools.partial(_crash_once, marker)),
    )
    assert marker.exists()  # one worker died ...
    assert _sha(path) == _sha(local_file)  # ... and its task ran again


def test_a_failed_run_resumes_from_its_shards(local_file, tmp_path):
    data = tmp_path / "data"
    specs = dataset.split_episodes(dataset.get_split("iid"), N)
    failing = functools.partial(_fail_last, specs[2].seed, str(data / "00000-00002.npz"))
    with pytest.raises(RuntimeError, match="injected failure"):
        generate("iid", data_dir=data, limit=N, progress=False, backend=RayBackend(simulate=failing))
    assert not (data / local_file.name).exists()
    assert not list(data.glob("**/.*.tmp*"))  # no truncated file either
    [kept] = data.glob(".shards/*/00000-00002.npz")
    seen = tmp_path / "seen"
    seen.mkdir()
    path = generate(
        "iid", data_dir=data, limit=N, progress=False, backend=RayBackend(simulate=functools.partial(_recording, seen))
    )
    assert sorted(p.name for p in seen.iterdir()) == [str(specs[2].seed)]  # only the missing shard ran
    assert _sha(path) == _sha(local_file)


def test_unstable_episodes_are_reported_as_local_reports_them(tmp_path):
    seed = dataset.split_episodes(dataset.get_split("iid"), N)[1].seed
    backend = RayBackend(simulate=functools.partial(_unstable_for, seed))
    with pytest.raises(UnstableEpisodeError, match=r"(?s)1 unstable episode\(s\).*index 1 k=.* shape box.*BADQACC"):
        generate("iid", data_dir=tmp_path, limit=N, progress=False, backend=backend)
    assert not list(tmp_path.glob("*.npz"))
    assert [p.name for p in tmp_path.glob(".shards/*/*.npz")] == ["00002-00003.npz"]  # the stable shard is kept


def test_without_ray_the_error_names_the_extra_and_nothing_is_written(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    assert main(["generate", "--split", "iid", "--limit", "1", "--backend", "ray", "--out", str(tmp_path)]) == 2
    assert RAY_EXTRA in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_an_unreachable_ray_address_is_named_and_nothing_is_written(tmp_path, monkeypatch, capsys):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # as if this process had not joined a Ray yet
    assert main(["probe-bank", "--split", "val_log", "--backend", "ray", "--out", str(tmp_path / "b.npz")]) == 2
    err = capsys.readouterr().err
    assert f"RAY_ADDRESS='127.0.0.1:{port}' is unreachable" in err
    assert not list(tmp_path.iterdir())


def test_open_backend_refuses_an_unknown_name():
    with pytest.raises(BackendError, match=r"backend 'dask' unknown; expected one of \('local', 'ray'\)"):
        with open_backend("dask"):
            pass


def test_pieces_keep_every_cpu_busy_and_never_exceed_a_shard():
    assert piece_size(4500, 4, 30) == 30
    assert piece_size(4500, 16, 30) == 18
    assert piece_size(4500, 256, 30) == 2
    assert piece_size(40, 2, 30) == 2
    assert piece_size(3, 2, 2) == 1

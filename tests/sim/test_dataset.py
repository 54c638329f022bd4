import hashlib
import json

import numpy as np
import pytest

import sim.dataset as dataset
from sim.dataset import dataset_filename, generate, load_split, read_dataset, write_npz
from sim.episode import EpisodeSpec, UnstableEpisodeError
from sim.scene import Pose
from sim.splits import get_split


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def iid3(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    return generate("iid", data_dir=folder, limit=3, progress=False)


def test_generated_file_holds_labels_and_metadata(iid3):
    ds = read_dataset(iid3)
    assert iid3.name == dataset_filename("iid", 3) == "iid.first3.npz"
    assert ds.obs.shape == (3, 2200, 33) and ds.obs.dtype == np.float32
    assert list(ds.shape) == [0, 1, 2] and set(ds.scale) == {1.0} and ds.scale.dtype == np.float64
    m = ds.metadata
    assert m["schema_version"] == dataset.SCHEMA_VERSION and m["complete"] is False
    assert m["episodes"] == 3 and m["split_episodes"] == 210 and m["dt"] == 0.001
    assert m["split"]["name"] == "iid" and len(m["channels"]) == 33
    assert "summary" not in m and "3 of 210 episodes (partial)" in ds.summary()
    # A plain numpy reader needs no pickle.
    with np.load(iid3, allow_pickle=False) as z:
        assert json.loads(str(z["metadata"]))["mujoco_version"]


def test_rerun_gives_identical_bytes_and_resumes_after_an_interruption(iid3, tmp_path, monkeypatch):
    monkeypatch.setattr(dataset, "SHARD_EPISODES", 2)
    real = dataset.run_episodes
    calls = []

    def failing(specs, *args, **kwargs):
        calls.append(len(specs))
        if len(calls) == 2:
            raise KeyboardInterrupt("simulated interruption")
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(dataset, "run_episodes", failing)
    with pytest.raises(KeyboardInterrupt):
        generate("iid", data_dir=tmp_path, limit=3, progress=False)
    assert not (tmp_path / "iid.first3.npz").exists()
    assert not list(tmp_path.glob("**/*.tmp*"))
    calls.clear()
    monkeypatch.setattr(dataset, "run_episodes", real)
    spied = []

    def spy(specs, *args, **kwargs):
        spied.append(len(specs))
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(dataset, "run_episodes", spy)
    path = generate("iid", data_dir=tmp_path, limit=3, progress=False)
    assert spied == [1]  # only the missing shard was simulated
    assert _sha(path) == _sha(iid3)


def test_partial_file_is_never_taken_for_the_whole_split(iid3):
    with pytest.raises(FileNotFoundError, match="generate --split iid"):
        load_split("iid", iid3.parent)
    assert len(load_split("iid", iid3.parent, limit=3)) == 3
    # A partial file renamed to the whole split's name is refused too.
    fake = iid3.parent / "fake"
    fake.mkdir()
    (fake / "iid.npz").write_bytes(iid3.read_bytes())
    with pytest.raises(ValueError, match="expected 210"):
        load_split("iid", fake)


def test_reader_refuses_another_schema_or_malformed_arrays(iid3, tmp_path):
    with np.load(iid3, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["metadata"]))

    bad_schema = dict(arrays, metadata=np.array(json.dumps({**meta, "schema_version": 99})))
    write_npz(tmp_path / "a.npz", bad_schema)
    with pytest.raises(ValueError, match="schema version 99"):
        read_dataset(tmp_path / "a.npz")

    write_npz(tmp_path / "b.npz", dict(arrays, obs=arrays["obs"][:, :, :30]))
    with pytest.raises(ValueError, match=r"'obs' must be float32 of shape \(3, 2200, 33\)"):
        read_dataset(tmp_path / "b.npz")

    write_npz(tmp_path / "c.npz", dict(arrays, stiffness=arrays["stiffness"][:2]))
    with pytest.raises(ValueError, match="'stiffness'"):
        read_dataset(tmp_path / "c.npz")

    write_npz(tmp_path / "d.npz", {k: v for k, v in arrays.items() if k != "metadata"})
    with pytest.raises(ValueError, match="metadata"):
        read_dataset(tmp_path / "d.npz")


def test_unstable_episodes_are_reported_and_not_stored(tmp_path, monkeypatch):
    split = get_split("iid")
    unstable = EpisodeSpec("box", "normal", 1e5, Pose(), seed=1)
    monkeypatch.setattr(dataset, "split_episodes", lambda *a, **k: [unstable])
    with pytest.raises(UnstableEpisodeError, match=r"split 'iid' index 0 k=100000 N/m"):
        generate(split.name, data_dir=tmp_path, limit=1, progress=False)
    assert not list(tmp_path.glob("**/*.npz"))


def test_noise_split_derived_from_stored_iid_equals_one_simulated_from_scratch(iid3, tmp_path, monkeypatch):
    real = dataset.run_episodes
    scratch = generate("small_noise", data_dir=tmp_path, limit=3, progress=False)

    def forbidden(*args, **kwargs):
        raise AssertionError("the noise split should be derived from the stored iid episodes")

    monkeypatch.setattr(dataset, "run_episodes", forbidden)
    derived = generate("small_noise", data_dir=iid3.parent, limit=3, progress=False)
    monkeypatch.setattr(dataset, "run_episodes", real)
    assert _sha(derived) == _sha(scratch)
    ds, clean = read_dataset(derived), read_dataset(iid3)
    assert not np.array_equal(ds.obs, clean.obs) and np.array_equal(ds.obs[:, :, 22:], clean.obs[:, :, 22:])


def test_full_split_copies_the_stored_standard_episodes_and_equals_one_simulated_from_scratch(tmp_path, monkeypatch):
    # full's first 4 episodes: pose 0, k = 1, the three normal shapes (standard's first 3), one big cylinder.
    scratch = generate("full", data_dir=tmp_path / "scratch", limit=4, progress=False)
    cache = tmp_path / "cache"
    standard = generate("standard", data_dir=cache, limit=3, progress=False)
    real, simulated = dataset.run_episodes, []

    def counting(specs, *args, **kwargs):
        simulated.extend(specs)
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(dataset, "run_episodes", counting)
    derived = generate("full", data_dir=cache, limit=4, progress=False)
    assert [(s.shape, s.scale) for s in simulated] == [("cylinder", 1.08)]
    assert _sha(derived) == _sha(scratch)
    full, std = read_dataset(derived), read_dataset(standard)
    assert np.array_equal(full.obs[:3], std.obs) and np.array_equal(full.seed[:3], std.seed)


def test_first_episodes_of_a_stored_complete_split_are_sliced_not_simulated(tmp_path, monkeypatch):
    # A three-episode stand-in for iid: pose 0, k = 3, the three shapes (iid's own first three grasps).
    from sim.splits import SplitDef

    tiny = SplitDef("iid", "iid", "test", ("normal",), (3.0,), poses=1)
    monkeypatch.setattr(dataset, "get_split", lambda name: tiny)
    whole = generate("iid", data_dir=tmp_path, progress=False)
    assert whole.name == "iid.npz" and read_dataset(whole).metadata["complete"]

    def forbidden(*args, **kwargs):
        raise AssertionError("the first episodes should come from the stored complete split")

    monkeypatch.setattr(dataset, "generate", forbidden)
    part = load_split("iid", tmp_path, 2, generate_missing=True)
    full = read_dataset(whole)
    assert len(part) == 2 and part.metadata["episodes"] == 2 and part.metadata["complete"] is False
    assert np.array_equal(part.obs, full.obs[:2]) and np.array_equal(part.seed, full.seed[:2])
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["iid.npz"]


def test_a_stored_data_set_is_kept_unless_forced(tmp_path, monkeypatch):
    path = generate("iid", data_dir=tmp_path, limit=2, progress=False)
    before = _sha(path)
    real = dataset.run_episodes
    spied = []

    def spy(specs, *args, **kwargs):
        spied.append(len(specs))
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(dataset, "run_episodes", spy)
    assert generate("iid", data_dir=tmp_path, limit=2, progress=False) == path
    assert spied == []  # the same data set is already there: nothing simulated
    # Another seed is another data set: the file is replaced.
    generate("iid", data_dir=tmp_path, limit=2, base_seed=1, progress=False)
    assert spied == [2] and _sha(path) != before
    generate("iid", data_dir=tmp_path, limit=2, base_seed=1, progress=False, force=True)
    assert spied == [2, 2]


def test_a_random_split_stores_its_continuous_scales_as_float_labels(tmp_path):
    from sim.splits import split_episodes

    path = generate("world_test", data_dir=tmp_path, limit=3, progress=False)
    ds = read_dataset(path)
    specs = split_episodes(get_split("world_test"), 3)
    assert ds.scale.dtype == np.float64 and list(ds.scale) == [s.scale for s in specs]
    assert list(ds.stiffness) == [s.stiffness for s in specs] and len(set(ds.scale)) == 1  # one object, 3 shapes
    assert ds.metadata["split"]["objects"]["count"] == 70
    assert "scales: x" in ds.summary()
    assert load_split("world_test", tmp_path, 3).scale[0] == specs[0].scale


def test_a_schema_1_file_is_still_read_with_its_size_index_as_a_scale(iid3, tmp_path):
    with np.load(iid3, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["metadata"])) | {"schema_version": 1}
    arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True))
    del arrays["scale"]
    arrays["size"] = np.array([2, 0, 1], dtype=np.int8)  # big, small, normal
    write_npz(tmp_path / "old.npz", arrays)
    ds = read_dataset(tmp_path / "old.npz")
    assert list(ds.scale) == [1.08, 0.92, 1.0]
    arrays["size"] = np.array([2, 0, 7], dtype=np.int8)
    write_npz(tmp_path / "bad.npz", arrays)
    with pytest.raises(ValueError, match="schema-1 'size' must be int8 indices"):
        read_dataset(tmp_path / "bad.npz")
    arrays["metadata"] = np.array(json.dumps(meta | {"schema_version": 9}, sort_keys=True))
    write_npz(tmp_path / "future.npz", arrays)
    with pytest.raises(ValueError, match="schema version 9"):
        read_dataset(tmp_path / "future.npz")


def test_a_profile_other_than_table1_has_its_own_file_and_is_refused_as_another(tmp_path):
    from sim.constants import QCMD_SLICE
    from sim.files import DataFileError
    from sim.profiles import STAIR

    assert dataset_filename("iid") == "iid.npz"
    assert dataset_filename("iid", 3, 2, "stair") == "iid@stair.probe2.first3.npz"
    path = generate("iid", data_dir=tmp_path, limit=2, progress=False, profile=STAIR)
    assert path.name == "iid@stair.first2.npz"
    ds = load_split("iid", tmp_path, limit=2, profile=STAIR)
    assert ds.metadata["profile"] == "stair"
    np.testing.assert_allclose(ds.obs[0, 1000, QCMD_SLICE], STAIR.commands()[1000], atol=1e-6)
    with pytest.raises(FileNotFoundError, match="--profile stair"):
        load_split("iid", tmp_path / "empty", limit=1, profile=STAIR)
    # A table1 request never reads the stair file, and a stair file renamed to table1's is refused.
    path.rename(tmp_path / "iid.first2.npz")
    with pytest.raises(DataFileError, match="probe profile 'stair', expected 'table1'"):
        load_split("iid", tmp_path, limit=2)


def test_a_profile_redefined_under_its_name_is_not_mistaken_for_the_old_one(tmp_path):
    from sim.files import DataFileError
    from sim.profiles import STAIR, TABLE1, CommandProfile, Phase

    assert TABLE1.fingerprint() == TABLE1.fingerprint() and STAIR.fingerprint() != TABLE1.fingerprint()
    path = generate("iid", data_dir=tmp_path, limit=1, progress=False, profile=STAIR)
    assert read_dataset(path).metadata["profile_sha256"] == STAIR.fingerprint()
    assert "profile_sha256" not in read_dataset(generate("iid", data_dir=tmp_path, limit=1, progress=False)).metadata
    edited = CommandProfile("stair", (Phase(0.0, 2.2, "hold", {"ffj1": 0.5}),), sense=STAIR.sense)
    with pytest.raises(DataFileError, match="another definition of probe profile 'stair'"):
        load_split("iid", tmp_path, limit=1, profile=edited)

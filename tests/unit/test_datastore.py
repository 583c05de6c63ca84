"""The one dataset store: its fingerprint scheme, and datasets that travel (`harness data <env> --export
FILE`, `--import FILE`): the same arrays and fingerprint on the other side, bad files refused in one line."""

import json

import h5py
import numpy as np
import pytest

from envs.aim import dataset as ad
from envs.kitchen import dataset as kd
from envs.kitchen.importers import detect
from harness.api import fingerprint
from harness.cli import main
from harness.datastore import MANIFEST, DatasetError
from tests.kitchen_files import store_arrays, write_d4rl


def _kitchen(tmp_path, lengths=(5, 3)):
    return kd.write(tmp_path / "a" / "kitchen-scripted-n2-s0", store_arrays(lengths),
                    {"source": "scripted", "generator": "kitchen-test-1", "seed": 0, "count": len(lengths),
                     "dart": 0.0})


def test_the_fingerprint_is_of_the_arrays_and_the_generator_not_of_the_file(tmp_path):
    data = _kitchen(tmp_path)
    a = store_arrays()
    assert data.fingerprint == fingerprint(*(a[k] for k in kd.ARRAYS), salt="kitchen-test-1")
    assert data.manifest["store"] == 1 and data.manifest["episodes"] == 2 and data.manifest["tuples"] == 8


def test_kitchen_export_imports_to_the_same_fingerprint_and_arrays(tmp_path):
    data = _kitchen(tmp_path)
    path = kd.STORE.export(tmp_path / "a" / data.name, tmp_path / "out" / "k.hdf5")
    assert detect(path) == "harness" and not list(path.parent.glob(".*"))  # no temporary file left
    back = kd.import_dataset(path, root=tmp_path / "b")  # the layout is detected
    assert back.name == data.name and back.fingerprint == data.fingerprint
    for k in kd.ARRAYS:
        got, want = getattr(back, k), getattr(data, k)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), k
    assert (back.manifest["imported_from"] == str(path.resolve())
            and back.manifest["generator"] == "kitchen-test-1")
    with h5py.File(path) as f:  # Minari's fields, one group an episode
        assert list(f["episode_1"]) == ["actions", "observations", "rewards", "terminations", "truncations"]
        np.testing.assert_array_equal(f["episode_1/observations"], data.states[5:])
        assert f["episode_0/terminations"][-1] and not f["episode_1/terminations"][-1]  # 4 tasks done, or not
        assert f["episode_1/truncations"][-1] and f.attrs["fingerprint"] == data.fingerprint
        assert f.attrs["generator"] == "kitchen-test-1" and f.attrs["seed"] == 0
    # the scripted set found under its name is the imported one (the same generator and settings)
    assert kd.STORE.cached(tmp_path / "b" / data.name, {"generator": "kitchen-test-1", "count": 2},
                           "").fingerprint == data.fingerprint


def test_aim_export_rebuilds_the_frames_and_windows(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "a"))
    data, _ = ad.scripted(600, seed=3, width=32, height=18)  # 480 + 120: the last episode cut
    path = ad.STORE.export(tmp_path / "a" / data.name, tmp_path / "aim.hdf5")
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "b"))
    back = ad.import_path(path)
    assert back.name == data.name and back.fingerprint == data.fingerprint
    for k in ("frames", "starts", "actions", "lengths"):
        assert getattr(back, k).tobytes() == getattr(data, k).tobytes(), k
    assert all(back.episodes[k].tobytes() == data.episodes[k].tobytes() for k in data.episodes)
    with h5py.File(path) as f:
        assert f["episode_1/observations"].shape == (120, 3, 18, 32) and f["episode_1/truncations"][-1]
    again, built = ad.scripted(600, seed=3, width=32, height=18)  # `harness run` finds it: nothing is built
    assert not built and again.fingerprint == data.fingerprint


def test_the_cli_imports_an_export_and_exports_it_again(tmp_path, monkeypatch, capsys):
    data = _kitchen(tmp_path)
    first = kd.STORE.export(tmp_path / "a" / data.name, tmp_path / "k.hdf5")
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "b"))
    assert (main(["data", "kitchen", "--import", str(first), "--export", str(tmp_path / "again.h5"),
                  "--json"]) == 0)
    s = json.loads(capsys.readouterr().out)
    assert (s["name"] == data.name and s["fingerprint"] == data.fingerprint
            and s["export"].endswith("again.h5"))
    assert kd.STORE.read_export(tmp_path / "again.h5")[1]["fingerprint"] == data.fingerprint


def _damage(path, how):
    if how == "not hdf5":
        path.write_text("observations,actions\n")
        return "not an HDF5 file"
    with h5py.File(path, "a") as f:
        if how == "missing field":
            del f["episode_1/actions"]
            return "episode_1/actions: missing"
        if how == "edited":
            f["episode_0/actions"][0, 0] += 1e-6
            return "fingerprint: the file claims"
        f.attrs["env"] = "aim"
        return "env: a dataset of 'aim', not 'kitchen'"


@pytest.mark.parametrize("how", ["not hdf5", "missing field", "edited", "another env"])
def test_a_bad_export_is_one_line_naming_the_file_and_the_field(tmp_path, monkeypatch, capsys, how):
    data = _kitchen(tmp_path)
    path = kd.STORE.export(tmp_path / "a" / data.name, tmp_path / "k.hdf5")
    expect = _damage(path, how)
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "b"))
    assert main(["data", "kitchen", "--import", str(path), "--layout", "harness"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and expect in err[0], err
    assert not (tmp_path / "b").exists()  # nothing written


def test_a_file_of_another_layout_is_not_read_as_an_export(tmp_path):
    src = write_d4rl(tmp_path / "k.hdf5")
    assert detect(src) == "d4rl"
    with pytest.raises(DatasetError, match="format: not a dataset export"):
        kd.import_dataset(src, layout="harness", root=tmp_path / "b")


def test_an_export_that_cannot_be_written_is_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    data = _kitchen(tmp_path)
    (tmp_path / "file").write_text("")
    with pytest.raises(DatasetError, match="cannot write"):
        kd.STORE.export(tmp_path / "a" / data.name, tmp_path / "file" / "k.hdf5")
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "a"))
    assert main(["data", "kitchen", "--import", "x", "--export", str(tmp_path / "k.npz")]) == 2
    assert "--export" in capsys.readouterr().err and not list(tmp_path.glob("*.partial"))


def _before_the_store(directory, fingerprint=None):
    """The manifest as the harness wrote it before the store: no ``store``, maybe another fingerprint."""
    path = directory / MANIFEST
    m = json.loads(path.read_text())
    del m["store"]
    m["fingerprint"] = fingerprint or m["fingerprint"]
    path.write_text(json.dumps(m))
    return path


def test_a_set_from_before_the_store_is_used_only_where_its_fingerprint_is_the_stores(tmp_path, monkeypatch):
    data = _kitchen(tmp_path)  # the kitchen's fingerprint was a hash of the npz file
    manifest = _before_the_store(tmp_path / "a" / data.name, "7965699281b6")
    with pytest.raises(DatasetError,
                       match=f"{manifest}: written by an older harness, whose fingerprint 79656"):
        kd.load(manifest.parent)
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "aim"))
    aim, _ = ad.scripted(480, seed=3, width=32, height=18)  # the aim's is what it was
    _before_the_store(tmp_path / "aim" / aim.name)
    again, built = ad.scripted(480, seed=3, width=32, height=18)
    assert not built and again.fingerprint == aim.fingerprint


def test_minari_reads_the_export(tmp_path):
    """Minari opens a directory holding ``main_data.hdf5`` and ``metadata.json``: the export is the first, and
    carries the second as ``harness/minari_metadata``."""
    minari = pytest.importorskip("minari")
    data = _kitchen(tmp_path)
    path = kd.STORE.export(tmp_path / "a" / data.name, tmp_path / "k.hdf5")
    d = tmp_path / "minari" / "data"
    d.mkdir(parents=True)
    (d / "main_data.hdf5").symlink_to(path)
    with h5py.File(path) as f:
        (d / "metadata.json").write_bytes(f["harness/minari_metadata"][()])
    ds = minari.MinariDataset(d)
    assert ds.total_episodes == 2 and ds.total_steps == 8 and ds.observation_space.shape == (30,)
    episodes = list(ds.iterate_episodes())
    np.testing.assert_array_equal(np.concatenate([e.observations for e in episodes]), data.states)
    np.testing.assert_array_equal(np.concatenate([e.actions for e in episodes]), data.actions)
    assert [bool(e.terminations[-1]) for e in episodes] == [True, False]


def test_the_aim_fingerprint_covers_what_a_model_trains_on_and_an_export_checks_the_rest(tmp_path,
                                                                                         monkeypatch):
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "a"))
    data, _ = ad.scripted(480, seed=3, width=32, height=18)
    assert data.fingerprint == fingerprint(data.frames, data.starts, data.actions, salt=ad.GENERATOR_VERSION)
    path = ad.STORE.export(tmp_path / "a" / data.name, tmp_path / "aim.hdf5")
    with h5py.File(path, "a") as f:
        f["harness/kills"][0] += 1  # not fingerprinted, but checked
    with pytest.raises(DatasetError, match=f"{path}: harness/kills: its sha256"):
        ad.STORE.read_export(path)

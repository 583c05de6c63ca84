"""Kitchen dataset storage, verification, summaries and importers (no simulator needed)."""

import json

import numpy as np
import pytest

from envs.kitchen import dataset as kd
from envs.kitchen.dataset import import_dataset
from envs.kitchen.env import history_windows
from envs.kitchen.importers import completions
from envs.kitchen.scoring import task_metrics
from envs.kitchen.tasks import TASKS
from tests.kitchen_files import episode_states, obs59, write_d4rl, write_minari, write_relay
from tests.kitchen_files import store_arrays as _arrays


def test_write_then_load_round_trips_and_fingerprints(tmp_path):
    a = _arrays()
    data = kd.write(tmp_path / "set", a, {"generator": "g1", "seed": 0, "count": 2})
    np.testing.assert_array_equal(data.states, a["states"])
    assert data.task_sequences() == [TASKS[:4], (TASKS[1], TASKS[0])]
    s, _ = data.episode(1)
    np.testing.assert_array_equal(s, a["states"][5:])
    again = kd.write(tmp_path / "other", a, {"generator": "g1", "seed": 0, "count": 2})
    assert again.fingerprint == data.fingerprint  # the fingerprint is the content's
    a["actions"][0, 0] += 1e-9
    assert kd.write(tmp_path / "third", a, {"generator": "g1"}).fingerprint != data.fingerprint
    assert not list(tmp_path.glob(".*"))  # no temporary directory left behind


@pytest.mark.parametrize("damage", ["truncate", "edit", "delete"])
def test_damaged_dataset_is_reported_naming_the_file(tmp_path, damage):
    kd.write(tmp_path / "set", _arrays(), {"generator": "g1"})
    npz = tmp_path / "set" / "demos.npz"
    raw = npz.read_bytes()
    if damage == "truncate":
        npz.write_bytes(raw[: len(raw) // 2])
    elif damage == "edit":
        npz.write_bytes(raw[:-10] + bytes(10))
    else:
        npz.unlink()
    with pytest.raises(kd.DatasetError, match=str(npz)):
        kd.load(tmp_path / "set")


def test_cached_set_of_another_generator_is_not_used(tmp_path):
    kd.write(tmp_path / kd.scripted_name(2, 0), _arrays(),
             {"generator": "old-version", "seed": 0, "count": 2})
    with pytest.raises(kd.DatasetError, match="manifest.json.*rebuild"):
        kd.scripted(2, 0, root=tmp_path)


def test_summary_counts(tmp_path):
    data = kd.write(tmp_path / "set", _arrays(), {"generator": "g1", "attempts": 4})
    s = kd.summary(data)
    assert s["demos"] == 2 and s["attempts"] == 4 and s["attempt_success"] == 0.5
    assert s["distinct_sequences"] == 2
    assert s["first_task_shares"] == {"microwave": 0.5, "kettle": 0.5}
    # 3 from start; 3 - 2 after kettle
    assert s["steps_per_task"]["microwave"]["mean"] == pytest.approx((3 + 1) / 2)
    assert s["steps_to_complete"]["1 tasks"] == 2.5
    json.dumps(s)
    card = kd.write_card(data, tmp_path / "card")
    assert card.is_file() and card.with_suffix(".png").is_file()


def test_history_windows_repeat_the_first_state_of_each_episode():
    states = np.arange(7, dtype=float)[:, None]
    w = history_windows(states, np.array([4, 3]), 2)
    np.testing.assert_array_equal(w[:, :, 0], [[0, 0], [0, 1], [1, 2], [2, 3], [4, 4], [4, 5], [5, 6]])


def test_task_metrics():
    m = task_metrics([[("kettle", 5), ("microwave", 9)], [], [("microwave", 3)], [("kettle", 1)]])
    assert m["tasks_mean"] == 1.0 and m["tasks_ge_1"] == 0.75 and m["tasks_ge_2"] == 0.25
    assert m["first/kettle"] == 0.5 and m["first/none"] == 0.25 and m["first/microwave"] == 0.25


def test_completion_rule_matches_the_env_threshold():
    s = np.zeros((10, 30))
    s[:, 23:30] = [-0.27, 0.35, 1.62, 1.0, 0, 0, 0]
    s[6:, 22] = -0.46  # microwave door: |-0.46 + 0.75| = 0.29 < 0.3 from step 6
    s[:6, 22] = -0.44  # 0.31: not yet
    assert completions(s) == [("microwave", 6)]


def test_import_relay_layout_takes_the_first_30_columns(tmp_path):
    src = write_relay(tmp_path / "src", demos=3, steps=40)
    data = import_dataset(src, name="real", root=tmp_path / "data")
    obs, mask = np.load(src / "observations_seq.npy"), np.load(src / "existence_mask.npy").astype(bool)
    assert list(data.lengths) == [40, 37, 34]
    np.testing.assert_array_equal(data.states[:40], obs[0, :40, :30])
    np.testing.assert_array_equal(data.actions[40:77], np.load(src / "actions_seq.npy")[1, mask[1]])
    assert data.task_sequences() == [("microwave", "kettle")] * 3
    assert data.manifest["source"].startswith("imported relay")


def test_import_d4rl_splits_episodes_at_timeouts(tmp_path):
    data = import_dataset(write_d4rl(tmp_path / "k.hdf5", lengths=(30, 25)), root=tmp_path / "data")
    assert list(data.lengths) == [30, 25] and data.states.shape == (55, 30)
    assert (data.states[:, 0] < 1).all()  # no goal columns (7.0) in the state
    assert data.task_sequences()[0] == ("microwave", "kettle")


def test_import_minari_maps_the_59d_observation(tmp_path):
    path = write_minari(tmp_path / "m.hdf5", lengths=(20, 26))
    data = import_dataset(path, root=tmp_path / "data")
    assert list(data.lengths) == [20, 26]
    import h5py

    with h5py.File(path) as f:
        o = np.asarray(f["episode_0/observations/observation"])
    np.testing.assert_array_equal(data.states[:20, :9], o[:20, :9])
    np.testing.assert_array_equal(data.states[:20, 9:], o[:20, 18:39])
    assert (data.states != 5.0).all()  # no velocity columns


def test_import_errors_name_the_file(tmp_path):
    with pytest.raises(kd.DatasetError, match="no such file"):
        import_dataset(tmp_path / "nope.hdf5")
    (tmp_path / "empty").mkdir()
    with pytest.raises(kd.DatasetError, match="observations_seq.npy"):
        import_dataset(tmp_path / "empty")
    bad = write_relay(tmp_path / "bad", demos=2, steps=10)
    np.save(bad / "actions_seq.npy", np.zeros((2, 10, 7)))
    with pytest.raises(kd.DatasetError, match="actions_seq.npy"):
        import_dataset(bad)
    with pytest.raises(kd.DatasetError, match="valid layouts"):
        import_dataset(bad, layout="csv")


def test_obs59_helper_is_consistent_with_the_state_columns():
    from envs.kitchen.sim import state_of

    s = episode_states(5, np.random.default_rng(1))
    np.testing.assert_array_equal(state_of(obs59(s)), s)


def test_real_env_prepares_the_imported_set_not_a_scripted_one():
    from harness.registry import ENVS

    env = ENVS.get("kitchen-real-v0")()
    env.prepare()
    assert env.load_data().name == "kitchen-imported"
    assert env.demonstrations().obs.shape[1:] == (2, 30)

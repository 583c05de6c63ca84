"""The aim env: its dataset's windows are the frames the player saw, fixed-rate play charges latency, the
mixed action trains a click by cross-entropy."""

import time

import numpy as np
import pytest

from envs.aim import dataset as ad
from envs.aim.env import FRAME_MS, AimEnv, calibrate, frames_missed, play
from envs.aim.game import HEAD_RGB, AimGame
from envs.aim.player import ScriptedPlayer, play_episode
from harness.api import Dataset, FrameWindows, Policy
from harness.registry import METHODS
from harness.specs import Budget


def test_dataset_rows_are_the_observations_the_player_acted_on(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path))
    data, built = ad.scripted(600, seed=3, width=32, height=18)
    assert built and len(data.actions) == 600 and list(data.lengths) == [480, 120]  # the last episode cut
    again, built_again = ad.scripted(600, seed=3, width=32, height=18)
    assert not built_again and again.fingerprint == data.fingerprint
    windows = FrameWindows(data.frames, data.starts, ad.HISTORY)
    obs, actions, _ = play_episode(AimGame(width=32, height=18), ScriptedPlayer(), seed=3 * 100_003)
    np.testing.assert_array_equal(windows[np.arange(480)], np.stack(obs))
    np.testing.assert_array_equal(data.actions[:480], np.stack(actions))
    # a subset stays windowed and gives the same rows
    d = Dataset("x", windows, data.actions, data.fingerprint).subset(50, seed=1)
    assert isinstance(d.obs, FrameWindows) and d.obs.shape == (50, 4, 3, 18, 32)
    with pytest.raises(TypeError, match="not stacked whole"):
        np.asarray(windows)  # 2.8 GB at the default size: never by accident
    s = ad.summary(data)
    assert s["tuples"] == 600 and s["kills_per_minute"] > 10 and sum(s["target_preference"].values()) == 2
    (tmp_path / data.name / "demos.npz").write_bytes(b"changed")
    with pytest.raises(ad.DatasetError, match="sha256 differs"):
        ad.load(tmp_path / data.name)


def test_frames_missed_follows_the_frame_budget():
    assert ([frames_missed(ms) for ms in (0, 5, FRAME_MS, FRAME_MS + 1, 2 * FRAME_MS, 10 * FRAME_MS)]
            == [0, 0, 0, 1, 1, 9])


class PixelAimbot(Policy):
    """Turns toward the centroid of the head-coloured pixels of the newest frame and clicks when on it."""

    def __init__(self, game: AimGame, sleep_s: float = 0.0) -> None:
        self.ppd, self.sleep_s = game.ppd, sleep_s

    def sample(self, obs, n=1, seed=None):
        if self.sleep_s:
            time.sleep(self.sleep_s)
        out = np.zeros((len(obs), n, 3), np.float32)
        for i, frame in enumerate(obs[:, -1]):
            ys, xs = np.nonzero(np.all(frame.transpose(1, 2, 0) == HEAD_RGB, axis=-1))
            if len(xs):
                h, w = frame.shape[1:]
                dx, dy = (xs.mean() + 0.5 - w / 2) / self.ppd, -(ys.mean() + 0.5 - h / 2) / self.ppd
                out[i, :] = [dx, dy, float(abs(dx) < 1.0 and abs(dy) < 1.0)]
        return out


def test_a_policy_ten_times_slower_than_the_frame_budget_scores_lower():
    games = [AimGame(episode_seconds=20) for _ in range(3)]
    bot = PixelAimbot(games[0])
    fast = play(bot, games, [5, 6, 7], 0, latency_ms=0.0)
    slow = play(bot, games, [5, 6, 7], 0, latency_ms=10 * FRAME_MS)
    kpm = [np.mean([i["kills_per_minute"] for i in r["infos"]]) for r in (fast, slow)]
    assert kpm[0] > 15 and kpm[1] < 0.5 * kpm[0]
    assert slow["missed"] == [9] * 3 and slow["decisions"] == 32  # 320 steps, one decision per 10
    assert all(len(a) == 320 for a in slow["actions"])
    # the executed actions repeat the previous decision for the missed frames
    a = slow["actions"][0]
    np.testing.assert_array_equal(a[10:19], np.repeat(a[9:10], 9, axis=0))


def test_calibration_measures_the_policy_and_the_default_charges_it():
    bot = PixelAimbot(AimGame(), sleep_s=0.14)  # over one frame's 125 ms: one frame missed
    obs = np.zeros((4, 4, 3, 54, 96), np.uint8)
    ms = calibrate(bot, obs, seed=0)
    assert 140 <= ms < 250 and frames_missed(ms) == 1


def test_mse_trains_a_binary_click_by_cross_entropy_and_samples_zero_or_one():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(512, 2, 3)).astype(np.float32)
    click = (obs[:, -1, 0] > 0).astype(np.float32)
    acts = np.stack([obs[:, -1, 1], obs[:, -1, 2], click], 1).astype(np.float32)
    cls = METHODS.get("mse")
    m = cls(cls.Config(), (2, 3), 3, "mlp_sieve", seed=0, action_kinds=("continuous", "continuous", "binary"))
    m.fit(Dataset("toy", obs, acts, "fp"), Budget(name="quick", epochs=16, batch_size=64, lr=1e-3))
    out = m.sample(obs[:200])[:, 0]
    assert set(np.unique(np.round(out[:, 2], 5))) <= {0.0, 1.0}
    assert (out[:, 2] == click[:200]).mean() > 0.9
    assert np.abs(out[:, :2] - acts[:200, :2]).mean() < 0.3


def test_the_env_describes_its_mixed_action():
    env = AimEnv()
    d = env.describe()
    assert d["action_kinds"] == ["continuous", "continuous", "binary"] and d["obs_shape"] == [4, 3, 54, 96]


def write_csgo_file(path, frames, ys, helper):
    import h5py

    with h5py.File(path, "w") as f:
        for i, (x, y, h) in enumerate(zip(frames, ys, helper, strict=True)):
            f[f"frame_{i}_x"], f[f"frame_{i}_y"], f[f"frame_{i}_helperarr"] = x, y, h
            f[f"frame_{i}_xaux"] = np.zeros(54)


def test_the_csgo_aim_layout_imports_into_the_same_arrays(tmp_path, monkeypatch):
    """Two files of the documented layout (frame_i_x (150, 280, 3), frame_i_y [11 keys, 2 clicks, 23 mouse-x
    and 15 mouse-y one-hot bins], frame_i_helperarr [kill, death]) become two episodes."""
    from envs.aim.importers import MOUSE_X, MOUSE_Y

    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "data"))
    rng = np.random.default_rng(0)
    src = tmp_path / "dataset_aim_expert"
    src.mkdir()
    expected = []
    for n, length in ((2, 7), (10, 5)):  # numeric order: file 2 before file 10
        frames = rng.integers(0, 255, size=(length, 150, 280, 3), dtype=np.uint8)
        ys, acts = [], []
        for _ in range(length):
            y = np.zeros(51)
            ix, iy, click = rng.integers(23), rng.integers(15), rng.integers(2)
            y[11], y[13 + ix], y[36 + iy] = click, 1, 1
            ys.append(y)
            acts.append((MOUSE_X[ix], MOUSE_Y[iy], click))
        write_csgo_file(src / f"hdf5_aim_july2021_expert_{n}.hdf5", frames, ys,
                        np.tile([[1, 0]], (length, 1)))
        expected.append((frames, np.asarray(acts, np.float32)))
    data = ad.import_csgo(src)
    assert list(data.lengths) == [7, 5] and list(data.episodes["kills"]) == [7, 5]
    np.testing.assert_array_equal(data.actions, np.concatenate([a for _, a in expected]))
    windows = FrameWindows(data.frames, data.starts, ad.HISTORY)
    assert windows.shape == (12, 4, 3, 150, 280)
    first, second = expected[0][0].transpose(0, 3, 1, 2), expected[1][0].transpose(0, 3, 1, 2)
    np.testing.assert_array_equal(windows[0], np.stack([first[0]] * 4))  # a reset's window
    np.testing.assert_array_equal(windows[6], first[3:7])
    np.testing.assert_array_equal(windows[7], np.stack([second[0]] * 4))  # the next file starts afresh
    assert ad.load(tmp_path / "data" / "aim-imported").fingerprint == data.fingerprint
    bad = tmp_path / "bad.hdf5"
    write_csgo_file(bad, frames[:1], [np.zeros(40)], [np.zeros(2)])
    with pytest.raises(ad.DatasetError, match="40 values, expected 51"):
        ad.import_csgo(bad, "bad")
    write_csgo_file(bad, frames[:1], [np.zeros(51)], [np.zeros(2)])  # no mouse bin set
    with pytest.raises(ad.DatasetError, match="must each be one-hot"):
        ad.import_csgo(bad, "bad")

"""The aim game: gymnasium's checker, determinism, hits where the crosshair is, a scoring that can fail."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.aim.game import AimGame, Enemy, register


def test_gymnasium_checker_and_registration():
    check_env(AimGame(), skip_render_check=False)
    register()
    env = gym.make("aim-v0", width=32, height=18)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 3, 18, 32) and obs.dtype == np.uint8
    assert AimGame(width=280, height=150).observation_space.shape == (4, 3, 150, 280)  # the paper's size


def test_importing_envs_registers_the_game_with_gymnasium():
    """As gymnasium_robotics does: ``import envs`` (here in a fresh interpreter) is enough for
    ``gym.make``."""
    code = ("import gymnasium, envs; env = gymnasium.make('aim-v0', width=32, height=18); "
            "obs, _ = env.reset(seed=0); print(obs.shape)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False,
                       cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 0, r.stderr[-1500:]
    assert r.stdout.strip() == "(4, 3, 18, 32)"


def play(env, seed, policy):
    obs, info = env.reset(seed=seed)
    frames, done = [obs], False
    while not done:
        obs, _, term, trunc, info = env.step(policy(env))
        frames.append(obs[-1])
        done = term or trunc
    return np.stack(frames[1:]), info


def aimbot(env):
    """Turn onto the nearest enemy's head and click when the crosshair is on it (true state)."""
    st = env.state()
    if not st["enemies"]:
        return np.zeros(3, np.float32)
    e = min(st["enemies"], key=lambda e: e["distance"])
    head = (e["neck"] + e["crown"]) / 2
    dx, dy = np.clip([e["rel_bearing"], head - st["pitch"]], -30, 30)
    on = env.target(env.yaw + dx, env.pitch + dy)[1] == "head"
    return np.array([dx, dy, 1.0 if on else 0.0], np.float32)


def test_same_seed_same_frames_and_score():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(480, 3)).astype(np.float32) * [10, 5, 1]
    it = iter(actions)
    a_frames, a_info = play(AimGame(episode_seconds=10), 5, lambda env: next(it))
    it = iter(actions)
    b_frames, b_info = play(AimGame(episode_seconds=10), 5, lambda env: next(it))
    assert np.array_equal(a_frames, b_frames) and a_info == b_info
    it = iter(actions)
    c_frames, _ = play(AimGame(episode_seconds=10), 6, lambda env: next(it))
    assert not np.array_equal(a_frames, c_frames)


def test_a_click_kills_on_the_head_and_wounds_on_the_body():
    env = AimGame()
    env.reset(seed=0)
    near, far = Enemy(bearing=0.0, distance=5.0, speed=0.0, drift=0.0), Enemy(0.0, 9.0, 0.0, 0.0)
    env.enemies = [far, near]
    head = (near.angles()["neck"] + near.angles()["crown"]) / 2
    body = (near.angles()["feet"] + near.angles()["neck"]) / 2
    assert env.target(0.0, head) == (near, "head")  # the nearer of two on the ray
    assert env.target(near.angles()["body_half"] * 2, body) == (None, "")  # beside it: a miss
    env.pitch = body
    env.step([0, 0, 1])
    assert (near.health, env.stats["kills"], env.stats["body_hits"]) == (1, 0, 1)
    env.step([0, 0, 1])
    assert env.stats["kills"] == 1 and near not in env.enemies  # two body hits kill
    env.enemies = [Enemy(0.0, 5.0, 0.0, 0.0)]
    env.pitch, env.yaw = head, 0.0
    env.step([0, 0, 1])
    assert env.stats["kills"] == 2 and env.stats["head_hits"] == 1  # one head hit kills


def test_the_frame_shows_the_enemy_at_the_crosshair_and_the_view_moves():
    env = AimGame()
    env.reset(seed=0)
    env.enemies = [Enemy(0.0, 4.0, 0.0, 0.0)]
    frame = env._render_frame()  # (3, h, w)
    h, w = frame.shape[1:]
    assert (frame[:, h // 2 + 3, w // 2] == [200, 40, 40]).all()  # body just below the crosshair
    env.enemies = []
    before = env._render_frame()
    env.step([7.0, 0, 0])
    env.enemies = []
    assert not np.array_equal(before, env._render_frame())  # floor stripes move with a turn


def test_an_aimbot_scores_far_above_random_play():
    rng = np.random.default_rng(0)
    _, bot = play(AimGame(episode_seconds=20), 1, aimbot)
    _, rnd = play(AimGame(episode_seconds=20), 1,
                  lambda env: rng.uniform([-30, -30, 0], [30, 30, 1]).astype(np.float32))
    assert bot["kills_per_minute"] > 5 * max(rnd["kills_per_minute"], 1.0)
    assert bot["hurts"] < rnd["hurts"]


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="at least 16 x 9"):
        AimGame(width=8)
    with pytest.raises(ValueError, match="max_enemies must be 1..8"):
        AimGame(max_enemies=0)

"""The scripted aim player: human-like (delayed, overshooting, multimodal, bursty) and far better than chance."""

import numpy as np

from envs.aim.game import AimGame, Enemy
from envs.aim.player import PREFERENCES, ScriptedPlayer, play_episode


def test_it_scores_far_above_random_play_and_varies_like_a_person():
    player, infos, prefs, heads, bodies = ScriptedPlayer(), [], set(), 0, 0
    for seed in range(4):
        _, _, info = play_episode(AimGame(episode_seconds=20), player, seed)
        infos.append(info)
        prefs.add(player.preference)
        heads, bodies = heads + info["head_hits"], bodies + info["body_hits"]
    assert min(i["kills_per_minute"] for i in infos) > 20  # random play kills none (test_aim_game)
    assert heads > 0.2 * (heads + bodies) and bodies > 0.2 * (heads + bodies)  # two aim points
    assert len(prefs) >= 2 and prefs <= set(PREFERENCES)


def test_reaction_delay_then_an_overshooting_saccade():
    game, player = AimGame(), ScriptedPlayer()
    delays, overshoots = [], []
    for seed in range(12):
        game.reset(seed=seed)
        game.enemies = [Enemy(bearing=20.0, distance=15.0, speed=0.0, drift=0.0)]
        player.reset(np.random.default_rng(seed))
        moves = [player.act(game) for _ in range(6)]
        first = next(i for i, m in enumerate(moves) if abs(m[0]) > 1e-6)
        delays.append(first)
        overshoots.append(moves[first][0] / 20.0 - 1)
    assert set(delays) <= {2, 3, 4} and len(set(delays)) >= 2  # 150-250 ms at 1/16 s a step, varying
    assert np.mean(overshoots) > 0.05  # saccades overshoot on average


def test_clicks_come_in_bursts_on_target():
    game, player = AimGame(), ScriptedPlayer()
    game.reset(seed=0)
    player.reset(np.random.default_rng(0))
    clicks = []
    for _ in range(40):  # a standing enemy in front: no kills (its health is refilled), just the clicking
        game.enemies = game.enemies[:1] or [Enemy(0.5, 12.0, 0.0, 0.0)]
        game.enemies[0].health = 99
        a = player.act(game)
        game.step(a)
        clicks.append(a[2] > 0.5)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, np.array(clicks, int), 0])))[::2]
    assert sum(clicks) >= 10 and max(runs) >= 2 and not all(clicks[10:])  # bursts with pauses

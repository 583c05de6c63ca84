"""The scripted aim player: human-like (delayed, overshooting, multimodal, bursty) and far better than
chance."""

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


def test_reaction_delay_then_an_overshooting_saccade_at_the_hands_speed():
    game, player = AimGame(), ScriptedPlayer()
    delays, overshoots, flick_steps, waiting = [], [], [], []
    for seed in range(12):
        game.reset(seed=seed)
        game.enemies = [Enemy(bearing=40.0, distance=15.0, speed=0.0, drift=0.0)]
        player.reset(np.random.default_rng(seed))
        moves, flicking = [], []
        for _ in range(9):  # the view is not turned: each move is the player's own, from one place
            moves.append(player.act(game))
            flicking.append(bool(np.abs(player._flick).max() > 0))
        first = next(i for i, m in enumerate(moves) if abs(m[0]) > 2.0)  # the waiting hand only trembles
        delays.append(first)
        waiting += [abs(m[0]) for m in moves[:first]]
        last = first + flicking[first:].index(False)  # the step that ends the flick
        flick_steps.append(last - first + 1)
        overshoots.append(sum(m[0] for m in moves[first : last + 1]) / 40.0 - 1)
    assert set(delays) <= {2, 3, 4} and len(set(delays)) >= 2  # 150-250 ms at 1/16 s a step, varying
    assert max(waiting) < 1.0 and 0 < np.mean(np.array(waiting) == 0) < 1  # at rest, or a small tremor
    assert np.mean(overshoots) > 0.05  # saccades overshoot on average
    assert set(flick_steps) <= {3, 4, 5} and len(set(flick_steps)) >= 2  # 46 deg at 150-300 deg/s


def test_it_aims_only_at_what_is_on_screen_and_scans_for_the_rest():
    game, player = AimGame(), ScriptedPlayer()
    game.reset(seed=0)
    game.enemies = [Enemy(bearing=120.0, distance=15.0, speed=0.0, drift=0.0)]  # behind the 90 deg view
    player.reset(np.random.default_rng(0))
    turns = [float(player.act(game)[0]) for _ in range(5)]
    assert player._target is None
    assert all(np.sign(t) == np.sign(turns[0]) and 2.0 < abs(t) < 7.0 for t in turns)  # 40-90 deg/s, one way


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

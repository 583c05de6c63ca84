"""A scripted, human-like aim player that sees the true game state (``AimGame.state()``).

What makes it human-like, each drawn from the player's own generator:
- a **target choice** among the enemies by a preference drawn per episode: the nearest, the most central
  (smallest turn) or the most dangerous (soonest to arrive), kept until the target dies;
- a **reaction delay** of 150-250 ms (2-4 steps at 1/16 s) after a new target is chosen, before moving;
- **saccades**: the first move to a target covers its angular error times (1 + overshoot), overshoot
  drawn around 15%, then corrections of a fraction of the remaining error each step;
- **noisy tracking**: motor noise that grows with the size of a move (signal-dependent) plus a floor;
- an **aim point** per target, the head (p = 0.6) or the centre of the body: a multimodal action;
- **click bursts**: on target (within a tolerance that depends on the aim point's size) it clicks for 1-3
  steps, then pauses 1-2 steps; now and then it clicks early, just before the crosshair arrives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs.aim.game import AimGame

STEP_MS = 1000 / 16
PREFERENCES = ("nearest", "central", "dangerous")


@dataclass(frozen=True)
class PlayerConfig:
    reaction_ms: tuple[float, float] = (150.0, 250.0)
    overshoot: tuple[float, float] = (0.15, 0.10)  # mean, sd of a saccade's overshoot (fraction of the error)
    correction: tuple[float, float] = (0.55, 0.85)  # fraction of the remaining error corrected per step
    motor_noise: float = 0.06  # sd of the noise per degree moved
    noise_floor: float = 0.15  # sd of the noise of any move (deg)
    p_head: float = 0.6
    burst: tuple[int, int] = (1, 3)
    pause: tuple[int, int] = (1, 2)
    p_early_click: float = 0.05


class ScriptedPlayer:
    """Plays one episode at a time: ``reset(rng)`` then ``act(game)`` per step."""

    def __init__(self, config: PlayerConfig | None = None) -> None:
        self.cfg = config or PlayerConfig()
        self.rng = np.random.default_rng(0)
        self.preference = PREFERENCES[0]
        self._target: int | None = None

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.preference = PREFERENCES[int(rng.integers(len(PREFERENCES)))]
        self._target = None  # the target enemy's uid (an object's id() can be reused once it is gone)
        self._wait = 0
        self._saccade = False
        self._aim_head = True
        self._burst = 0
        self._pause = 0

    def _choose(self, game: AimGame):
        enemies = game.enemies
        if self.preference == "nearest":
            return min(enemies, key=lambda e: e.distance)
        if self.preference == "central":
            return min(enemies, key=lambda e: abs(float(((e.bearing - game.yaw) + 180) % 360 - 180)))
        return min(enemies, key=lambda e: e.distance / max(e.speed, 1e-3))

    def act(self, game: AimGame) -> np.ndarray:
        c, rng = self.cfg, self.rng
        if not game.enemies:
            self._target = None
            return np.zeros(3, np.float32)
        target = next((e for e in game.enemies if e.uid == self._target), None)
        if target is None:  # a new target: react, then saccade
            target = self._choose(game)
            self._target = target.uid
            self._wait = round(rng.uniform(*c.reaction_ms) / STEP_MS)
            self._saccade = True
            self._aim_head = bool(rng.random() < c.p_head)
            self._burst = self._pause = 0
        if self._wait > 0:
            self._wait -= 1
            return np.zeros(3, np.float32)
        ang = target.angles()
        aim_elev = (ang["neck"] + ang["crown"]) / 2 if self._aim_head else (ang["feet"] + ang["neck"]) / 2
        err = np.array([((target.bearing - game.yaw) + 180) % 360 - 180, aim_elev - game.pitch])
        if self._saccade:
            gain = 1.0 + rng.normal(*c.overshoot)
            self._saccade = False
        else:
            gain = rng.uniform(*c.correction)
        move = err * gain
        move = move + rng.normal(0.0, c.motor_noise * np.abs(move) + c.noise_floor)
        lim = game.cfg.max_turn
        move = np.clip(move, -lim, lim)
        # click: on target after the move (tolerance: a fraction of the aim point's half size), in bursts
        half = ang["head_half"] if self._aim_head else ang["body_half"]
        on = np.abs(err - move).max() < 0.8 * half + 0.1
        click = False
        if self._pause > 0:
            self._pause -= 1
        elif on:
            if self._burst == 0:
                self._burst = int(rng.integers(c.burst[0], c.burst[1] + 1))
            click = True
            self._burst -= 1
            if self._burst == 0:
                self._pause = int(rng.integers(c.pause[0], c.pause[1] + 1))
        elif rng.random() < c.p_early_click and np.abs(err - move).max() < 3 * half + 0.5:
            click = True
        return np.array([move[0], move[1], 1.0 if click else 0.0], np.float32)


def play_episode(game: AimGame, player: ScriptedPlayer, seed: int) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """One episode: (observations, actions, final info); the player's generator is seeded from ``seed``."""
    obs, info = game.reset(seed=seed)
    player.reset(np.random.default_rng([seed, 1]))
    observations, actions, done = [], [], False
    while not done:
        a = player.act(game)
        observations.append(obs)
        actions.append(a)
        obs, _, term, trunc, info = game.step(a)
        done = term or trunc
    return observations, actions, info

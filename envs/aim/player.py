"""A scripted, human-like aim player that sees the true game state (``AimGame.state()``).

What makes it human-like, each drawn from the player's own generator:
- it sees **only what is on screen**: a new target is chosen among the enemies in the field of view (a
  target it is tracking it keeps when it drifts out); with enemies about but none in view it **scans**,
  turning at a steady speed (drawn per episode) in one direction, then back, until one comes into view;
- a **target choice** among the enemies in view by a preference drawn per episode: the nearest, the most
  central (smallest turn) or the most dangerous (soonest to arrive), kept until the target dies;
- a **reaction delay** of 150-250 ms (2-4 steps at 1/16 s) after a new target is chosen, before moving;
- **saccades**: the first move to a target covers its angular error times (1 + overshoot), overshoot
  drawn around 15%, at the hand's top speed (drawn per episode, 150-300 deg/s, so a wide flick takes
  several steps), then corrections of a fraction of the remaining error each step;
- **noisy tracking**: motor noise that grows with the size of a move (signal-dependent) plus a floor;
- an **aim point** per target, the head (p = 0.6) or the centre of the body: a multimodal action;
- **click bursts**: when it sees the crosshair on target (judged with perceptual noise, so some shots it
  believes on target miss) it starts a burst of 1-3 clicks and finishes it wherever the aim has gone by then
  (a committed spray), then pauses 1-2 steps; now and then it clicks early, just before the crosshair arrives;
- **a hand that is never quite still**: while it waits (no enemy, or reacting) the mouse rests (no motion)
  about half the steps and otherwise trembles a little, and with no enemy in view it eases the view back
  toward the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envs.aim.game import AimGame
from harness.portable import norm

STEP_MS = 1000 / 16
PREFERENCES = ("nearest", "central", "dangerous")


@dataclass(frozen=True)
class PlayerConfig:
    reaction_ms: tuple[float, float] = (150.0, 250.0)
    overshoot: tuple[float, float] = (0.15, 0.10)  # mean, sd of a saccade's overshoot (fraction of the error)
    correction: tuple[float, float] = (0.55, 0.85)  # fraction of the remaining error corrected per step
    # the hand's top speed in a saccade (deg/s), drawn per episode
    speed: tuple[float, float] = (150.0, 300.0)
    motor_noise: float = 0.06  # sd of the noise per degree moved
    noise_floor: float = 0.3  # sd of the noise of any move (deg)
    p_head: float = 0.6
    burst: tuple[int, int] = (1, 3)
    pause: tuple[int, int] = (1, 2)
    p_early_click: float = 0.05
    perception: float = 0.8  # sd of the perceived aim error, as a fraction of the aim point's half size
    rest_share: float = 0.5  # share of waiting steps on which the mouse does not move at all
    tremor: float = 0.12  # sd of a waiting hand's small moves (deg)
    recentre: float = 0.15  # share of the pitch off the horizon taken back per step with no enemy
    scan_speed: tuple[float, float] = (40.0, 90.0)  # turning while searching (deg/s), drawn per episode
    scan_span: float = 100.0  # a scan turns back after this many degrees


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
        self.top_speed = float(rng.uniform(*self.cfg.speed)) * STEP_MS / 1000  # deg per step
        self.scan_step = float(rng.uniform(*self.cfg.scan_speed)) * STEP_MS / 1000
        self._scan_dir = 1.0 if rng.random() < 0.5 else -1.0
        self._scanned = 0.0
        self._target = None  # the target enemy's uid (an object's id() can be reused once it is gone)
        self._wait = 0
        self._saccade = False
        self._flick = np.zeros(2)  # what is left of the saccade's planned move
        self._aim_head = True
        self._burst = 0
        self._pause = 0

    def _in_view(self, game: AimGame) -> list:
        """The enemies on screen: the centre of the body within the horizontal and vertical fields of view."""
        half_h = game.cfg.fov / 2
        half_v = half_h * game.cfg.height / game.cfg.width
        out = []
        for e in game.enemies:
            ang = e.angles()
            rel = ((e.bearing - game.yaw) + 180) % 360 - 180
            if abs(rel) < half_h and abs((ang["feet"] + ang["neck"]) / 2 - game.pitch) < half_v:
                out.append(e)
        return out

    def _choose(self, game: AimGame, enemies: list):
        if self.preference == "nearest":
            return min(enemies, key=lambda e: e.distance)
        if self.preference == "central":
            return min(enemies, key=lambda e: abs(float(((e.bearing - game.yaw) + 180) % 360 - 180)))
        return min(enemies, key=lambda e: e.distance / max(e.speed, 1e-3))

    def act(self, game: AimGame) -> np.ndarray:
        c, rng = self.cfg, self.rng
        if not game.enemies:
            self._target = None
            return self._idle(-c.recentre * game.pitch)
        target = next((e for e in game.enemies if e.uid == self._target), None)
        if target is None:
            seen = self._in_view(game)
            if not seen:  # enemies about, none on screen: search for one
                self._target = None
                return self._scan(game)
        if target is None:  # a new target: react, then saccade
            self._scanned = 0.0
            target = self._choose(game, seen)
            self._target = target.uid
            self._wait = round(rng.uniform(*c.reaction_ms) / STEP_MS)
            self._saccade = True
            self._flick = np.zeros(2)
            self._aim_head = bool(rng.random() < c.p_head)
            self._burst = self._pause = 0
        if self._wait > 0:
            self._wait -= 1
            return self._idle(0.0)
        ang = target.angles()
        aim_elev = (ang["neck"] + ang["crown"]) / 2 if self._aim_head else (ang["feet"] + ang["neck"]) / 2
        err = np.array([((target.bearing - game.yaw) + 180) % 360 - 180, aim_elev - game.pitch])
        if self._saccade:  # plan the flick: the error and its overshoot, run at the hand's top speed
            self._flick = err * (1.0 + rng.normal(*c.overshoot))
            self._saccade = False
        if np.abs(self._flick).max() > 0:
            move = self._flick * min(1.0, self.top_speed / norm(self._flick))
            self._flick = self._flick - move
            if norm(self._flick) < 1e-3:
                self._flick = np.zeros(2)
        else:
            move = err * rng.uniform(*c.correction)
        move = move + rng.normal(0.0, c.motor_noise * np.abs(move) + c.noise_floor)
        lim = game.cfg.max_turn
        move = np.clip(move, -lim, lim)
        # click: seen on target after the move (tolerance: a fraction of the aim point's half size, judged
        # with perceptual noise), then the burst is finished wherever the aim goes
        half = ang["head_half"] if self._aim_head else ang["body_half"]
        seen = err - move + rng.normal(0.0, c.perception * half, 2)
        on = np.abs(seen).max() < 0.8 * half + 0.1
        click = False
        if self._pause > 0:
            self._pause -= 1
        elif self._burst > 0 or on:
            if self._burst == 0:
                self._burst = int(rng.integers(c.burst[0], c.burst[1] + 1))
            click = True
            self._burst -= 1
            if self._burst == 0:
                self._pause = int(rng.integers(c.pause[0], c.pause[1] + 1))
        elif rng.random() < c.p_early_click and np.abs(seen).max() < 3 * half + 0.5:
            click = True
        return np.array([move[0], move[1], 1.0 if click else 0.0], np.float32)

    def _scan(self, game: AimGame) -> np.ndarray:
        """Turn at the scanning speed (with a little noise), back the other way after ``scan_span``
        degrees."""
        c, rng = self.cfg, self.rng
        if self._scanned >= c.scan_span:
            self._scan_dir, self._scanned = -self._scan_dir, 0.0
        dx = self._scan_dir * self.scan_step * (1.0 + rng.normal(0.0, 0.1))
        self._scanned += abs(dx)
        return np.array([dx, -c.recentre * game.pitch + rng.normal(0.0, c.tremor), 0.0], np.float32)

    def _idle(self, pitch_back: float) -> np.ndarray:
        """A waiting hand: at rest (no motion), or a small tremor with ``pitch_back`` toward the horizon."""
        c, rng = self.cfg, self.rng
        if rng.random() < c.rest_share:
            return np.zeros(3, np.float32)
        move = rng.normal(0.0, c.tremor, 2)
        return np.array([move[0], move[1] + pitch_back, 0.0], np.float32)


def play_episode(game: AimGame, player: ScriptedPlayer,
                 seed: int) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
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

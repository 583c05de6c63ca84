"""An aim-training game from pixels: the open stand-in for the paper's CSGO aim map.

The player stands fixed at the origin and turns (yaw, pitch, in degrees); enemies appear at random
bearings and distances and run at the player, drifting sideways. The view is rendered with numpy: sky
and floor split by a horizon that moves with the pitch, floor stripes fixed in the world (so a turn is
visible without an enemy in view), enemies as a body and a distinct head that shrink with distance,
and a crosshair at the centre. An action is a mouse move (dx, dy in degrees per step, bounded) and a
click (fired when above 0.5). A click whose crosshair ray meets a head kills; one that meets a body
wounds (two body hits kill); the nearest enemy on the ray takes the shot. An enemy that reaches the
player hurts and is gone. An episode is a fixed span of game time; the score is kills per minute.

Each step is one agent decision at the paper's rate, 8 Hz at half game speed: 1/16 s of game time.
Observations are the last ``history`` frames, (history, 3, height, width) uint8; 96 x 54 by default
(sized for this CPU), the paper's 280 x 150 as an option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from harness.portable import atan

EYE = 1.6  # eye height (m)
BODY_TOP, HEAD_TOP = 1.55, 1.8  # an enemy's neck and crown (m)
BODY_HALF, HEAD_HALF = 0.25, 0.12  # half widths (m)
REACH = 1.0  # an enemy this close hurts the player (m)
SKY_TOP, SKY_HORIZON = np.array([70, 120, 200]), np.array([170, 200, 235])
FLOOR_A, FLOOR_B = np.array([120, 100, 70]), np.array([100, 84, 58])
BODY_RGB, HEAD_RGB, CROSS_RGB = np.array([200, 40, 40]), np.array([240, 200, 60]), np.array([255, 255, 255])


def wrap(deg: np.ndarray | float) -> np.ndarray | float:
    """An angle in degrees into [-180, 180)."""
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


@dataclass
class Enemy:
    bearing: float  # world bearing (deg)
    distance: float  # (m)
    speed: float  # approach speed (m/s)
    drift: float  # sideways angular speed (deg/s)
    health: int = 2
    #: the enemy's number within its episode (a scripted player keeps its target by it)
    uid: int = 0

    def angles(self) -> dict[str, float]:
        """The enemy's angular extent seen from the player: half widths and elevations (deg)."""
        d = max(self.distance, 1e-3)
        # portable.atan, not math.atan: libm's varies with the CPU, and these reach the data
        deg = math.degrees
        return {"body_half": deg(atan(BODY_HALF / d)), "head_half": deg(atan(HEAD_HALF / d)),
                "feet": -deg(atan(EYE / d)), "neck": deg(atan((BODY_TOP - EYE) / d)),
                "crown": deg(atan((HEAD_TOP - EYE) / d))}


@dataclass
class GameConfig:
    width: int = 96
    height: int = 54
    history: int = 4
    fov: float = 90.0  # horizontal field of view (deg)
    step_seconds: float = 1 / 16  # game time per step: 8 Hz at half speed
    episode_seconds: float = 30.0
    max_enemies: int = 4
    spawn_per_second: float = 1.5  # arrivals while fewer than max_enemies are alive
    max_turn: float = 30.0  # |dx|, |dy| per step (deg)
    spawn_bearing: float = 75.0  # enemies appear within this many degrees of the current view
    spawn_distance: tuple[float, float] = (8.0, 25.0)
    speed: tuple[float, float] = (1.5, 4.0)
    drift: float = 12.0  # |sideways angular speed| up to this (deg/s)
    pitch_limit: float = 45.0
    stripes: float = 15.0  # floor stripe width (deg of world bearing)

    @property
    def steps(self) -> int:
        return round(self.episode_seconds / self.step_seconds)


class AimGame(gym.Env):
    """The aim-training game (gymnasium API); ``state()`` gives the true game state (scripted players)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 16}

    def __init__(self, render_mode: str | None = None, width: int = 96, height: int = 54, history: int = 4,
                 episode_seconds: float = 30.0, max_enemies: int = 4) -> None:
        if width < 16 or height < 9:
            raise ValueError(f"aim frames must be at least 16 x 9 pixels, not {width} x {height}")
        if not 1 <= max_enemies <= 8:
            raise ValueError(f"max_enemies must be 1..8, not {max_enemies}")
        self.cfg = GameConfig(width=width, height=height, history=history, episode_seconds=episode_seconds,
                              max_enemies=max_enemies)
        self.render_mode = render_mode
        c = self.cfg
        self.observation_space = spaces.Box(0, 255, (c.history, 3, c.height, c.width), dtype=np.uint8)
        self.action_space = spaces.Box(np.array([-c.max_turn, -c.max_turn, 0.0], dtype=np.float32),
                                       np.array([c.max_turn, c.max_turn, 1.0], dtype=np.float32),
                                       dtype=np.float32)
        self.ppd = c.width / c.fov  # pixels per degree (square pixels)
        self.yaw = self.pitch = 0.0
        self.enemies: list[Enemy] = []
        self.t = 0
        self.spawned = 0
        self.frames: list[np.ndarray] = []
        self.stats: dict[str, int] = {}

    # --- dynamics -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.yaw = self.pitch = 0.0
        self.t = 0
        self.enemies = []
        self.spawned = 0
        self.stats = {"kills": 0, "hurts": 0, "shots": 0, "head_hits": 0, "body_hits": 0}
        self._spawn()
        frame = self._render_frame()
        self.frames = [frame] * self.cfg.history
        return self._obs(), self._info()

    def step(self, action):
        c = self.cfg
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), self.action_space.low,
                    self.action_space.high)
        self.yaw = float(wrap(self.yaw + a[0]))
        self.pitch = float(np.clip(self.pitch + a[1], -c.pitch_limit, c.pitch_limit))
        reward = 0.0
        if a[2] > 0.5:
            reward += self._shoot()
        dt = c.step_seconds
        for e in list(self.enemies):
            e.distance -= e.speed * dt
            e.bearing = float(wrap(e.bearing + e.drift * dt))
            if e.distance < REACH:
                self.enemies.remove(e)
                self.stats["hurts"] += 1
        # enemies arrive at a steady rate (a perfect player scores about 60 x spawn_per_second per minute at
        # most)
        if len(self.enemies) < c.max_enemies and self.np_random.random() < c.spawn_per_second * dt:
            self._spawn()
        self.t += 1
        self.frames = [*self.frames[1:], self._render_frame()]
        truncated = self.t >= c.steps
        return self._obs(), reward, False, truncated, self._info()

    def _spawn(self) -> None:
        c, rng = self.cfg, self.np_random
        self.spawned += 1
        self.enemies.append(Enemy(bearing=float(wrap(self.yaw
                                                     + rng.uniform(-c.spawn_bearing, c.spawn_bearing))),
                                  distance=float(rng.uniform(*c.spawn_distance)),
                                  speed=float(rng.uniform(*c.speed)),
                                  drift=float(rng.uniform(-c.drift, c.drift)), uid=self.spawned))

    def target(self, yaw: float | None = None, pitch: float | None = None) -> tuple[Enemy | None, str]:
        """The enemy the crosshair ray (at the current view, or the one given) meets first, and where:
        ``head``, ``body`` or ``""`` (a miss)."""
        yaw = self.yaw if yaw is None else yaw
        pitch = self.pitch if pitch is None else pitch
        best, part = None, ""
        for e in self.enemies:
            ang, rel = e.angles(), abs(float(wrap(e.bearing - yaw)))
            where = ("head" if rel <= ang["head_half"] and ang["neck"] <= pitch <= ang["crown"] else
                     "body" if rel <= ang["body_half"] and ang["feet"] <= pitch < ang["neck"] else "")
            if where and (best is None or e.distance < best.distance):
                best, part = e, where
        return best, part

    def _shoot(self) -> float:
        self.stats["shots"] += 1
        e, part = self.target()
        if e is None:
            return 0.0
        self.stats[f"{part}_hits"] += 1
        e.health -= 2 if part == "head" else 1
        if e.health <= 0:
            self.enemies.remove(e)
            self.stats["kills"] += 1
            return 1.0
        return 0.0

    # --- observation ----------------------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        return np.stack(self.frames)

    def _info(self) -> dict:
        minutes = max(self.t * self.cfg.step_seconds, 1e-9) / 60.0
        return {**self.stats, "game_seconds": self.t * self.cfg.step_seconds,
                "kills_per_minute": self.stats["kills"] / minutes if self.t else 0.0}

    def state(self) -> dict:
        """The true game state: the view and every enemy's bearing relative to it, distance and extent."""
        return {"yaw": self.yaw, "pitch": self.pitch, "t": self.t,
                "enemies": [{"rel_bearing": float(wrap(e.bearing - self.yaw)), "distance": e.distance,
                             "speed": e.speed, "drift": e.drift, "health": e.health, **e.angles()}
                            for e in self.enemies]}

    def render(self):
        return self.frames[-1].transpose(1, 2, 0).copy() if self.frames else None

    def _render_frame(self) -> np.ndarray:
        """One frame, (3, height, width) uint8."""
        c = self.cfg
        h, w, ppd = c.height, c.width, self.ppd
        rows = np.arange(h)[:, None]
        cols = np.arange(w)[None, :]
        # elevation (deg above the horizon) of each row, bearing (world) of each column
        elev = self.pitch - (rows + 0.5 - h / 2) / ppd
        bearing = self.yaw + (cols + 0.5 - w / 2) / ppd
        img = np.empty((h, w, 3), dtype=np.float64)
        sky = elev >= 0
        frac = np.clip(elev / 45.0, 0, 1)[..., None]
        sky_rgb = SKY_HORIZON * (1 - frac) + SKY_TOP * frac  # (h, 1, 3)
        stripe = (np.floor(wrap(bearing) / c.stripes).astype(int) % 2 == 0)[..., None]  # (1, w, 1)
        floor_rgb = np.where(stripe, FLOOR_A, FLOOR_B)  # (1, w, 3)
        img[:] = np.where(sky[..., None], sky_rgb, floor_rgb)
        for e in sorted(self.enemies, key=lambda e: -e.distance):  # far to near
            ang = e.angles()
            x0 = w / 2 + float(wrap(e.bearing - self.yaw)) * ppd
            for half, lo, hi, rgb in ((ang["body_half"], ang["feet"], ang["neck"], BODY_RGB),
                                      (ang["head_half"], ang["neck"], ang["crown"], HEAD_RGB)):
                xa, xb = math.floor(x0 - half * ppd), math.ceil(x0 + half * ppd)
                ya = math.floor(h / 2 - (hi - self.pitch) * ppd)
                yb = math.ceil(h / 2 - (lo - self.pitch) * ppd)
                xa, xb, ya, yb = max(xa, 0), min(xb, w), max(ya, 0), min(yb, h)
                if xa < xb and ya < yb:
                    img[ya:yb, xa:xb] = rgb
        cy, cx, arm = h // 2, w // 2, max(1, w // 48)
        img[cy, cx - arm : cx + arm + 1] = CROSS_RGB
        img[cy - arm : cy + arm + 1, cx] = CROSS_RGB
        return img.astype(np.uint8).transpose(2, 0, 1)


def register() -> None:
    """Register ``aim-v0`` with gymnasium (once; ``import envs`` already does)."""
    from envs import register_gymnasium

    register_gymnasium()

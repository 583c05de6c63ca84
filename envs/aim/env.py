"""The aim game as a harness env, ``aim-v0``: pixel observations, a mixed action, fixed-rate play.

Observations are the last 4 frames, (4, 3, 54, 96) uint8 (96 x 54 is sized for this CPU; the paper's
280 x 150 is the game's option); actions are mouse dx, dy (degrees a step, within +-30) and a click
(``binary``: fired above 0.5). Demonstrations: the scripted human-like player's set (``harness data
aim``; ``HARNESS_AIM_TUPLES`` sets another count, for quick checks).

**Fixed-rate play.** The game runs at the paper's rate, 8 decisions a second of real time at half game
speed (1/16 s of game time a step), so a policy has ``FRAME_MS`` = 125 ms to answer. One that takes longer
misses frames: the game steps on with its last action repeated for each frame it missed, then takes the
new action (which was decided on the frame it started from). By default each policy is charged the
latency measured for it in a short calibration at the start of the evaluation (the median of
``CALIBRATION_CALLS`` timed calls at batch 1 after warm-up; recorded as ``latency_ms`` with the frames it
misses, ``frames_missed``), so that a noisy machine gives the same score for the same latency class;
``harness run --realtime`` (``RunOptions.realtime``, passed to ``evaluate``) charges each decision its own
wall-clock time instead, stepping the episodes one at a time.

Evaluation: ``n_eval`` episodes of ``EVAL_EPISODE_SECONDS`` game seconds (``HARNESS_AIM_EPISODE_SECONDS``
sets another length, for quick checks; episode ``i`` resets with seed
2_000_000 + i), played as one batch (one policy call per decision for all of them). Metrics: the game
score (kills per minute, the paper's frags per minute), accuracy, head share of hits, hurts per minute,
and the action-window Wasserstein of the executed actions against the demonstrations' at windows of 1,
16 and 32 steps (``harness.metrics.action_window_wasserstein``, windows past an episode's end dropped,
the subsample protocol: the mean of exact EMDs on 2,000-window subsamples). Artifacts:
``rollouts.npz`` (executed actions per episode, the first episode's view angles, a few of its frames)
and ``rollouts.json`` (per-episode stats, the latency charged).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from envs.aim import dataset as ad
from envs.aim.game import AimGame, register
from harness.api import NO_OPTIONS, Dataset, Env, FrameWindows, Policy, RunOptions
from harness.registry import ENVS

#: real time a decision may take: 8 Hz (the game at half speed, 1/16 s of game time a step)
FRAME_MS = 125.0
CALIBRATION_CALLS, CALIBRATION_WARMUP = 12, 3
EVAL_EPISODE_SECONDS = 30.0
EVAL_SEED = 2_000_000
WINDOWS = (1, 16, 32)
#: frames of the first evaluation episode kept for the episode figure
TRACE_FRAMES = (32, 96, 160, 224)




def frames_missed(latency_ms: float, frame_ms: float = FRAME_MS) -> int:
    """Frames a policy that answers in ``latency_ms`` misses before its action lands (0 within the budget)."""
    return max(0, math.ceil(latency_ms / frame_ms - 1e-9) - 1)


def calibrate(policy: Policy, obs: np.ndarray, seed: int) -> float:
    """The median ms of ``CALIBRATION_CALLS`` timed calls at batch 1 (after ``CALIBRATION_WARMUP``)."""
    for i in range(CALIBRATION_WARMUP):
        policy.sample(obs[i % len(obs)][None], n=1, seed=seed + i)
    ms = []
    for i in range(CALIBRATION_CALLS):
        o = obs[(CALIBRATION_WARMUP + i) % len(obs)][None]
        t0 = time.perf_counter()
        policy.sample(o, n=1, seed=seed + CALIBRATION_WARMUP + i)
        ms.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ms))


def play(policy: Policy, games: list[AimGame], seeds: list[int], sample_seed: int, latency_ms: float | None,
         realtime: bool = False) -> dict[str, Any]:
    """Play one episode in each game, all as one batch charged ``latency_ms`` a decision (or, in real time,
    one game at a time, each decision charged its own wall-clock time); returns the executed actions per
    episode, each episode's final info, the first episode's trace, and the frames missed per episode."""
    if not realtime:
        k = frames_missed(latency_ms or 0.0)
        return _play(policy, games, seeds, sample_seed, lambda ms: k)
    parts = [_play(policy, [g], [s], sample_seed + 7919 * i, frames_missed)
             for i, (g, s) in enumerate(zip(games, seeds, strict=True))]
    return {"actions": [a for p in parts for a in p["actions"]],
            "infos": [i for p in parts for i in p["infos"]], "trace": parts[0]["trace"],
            "decisions": sum(p["decisions"] for p in parts),
            "missed": [m for p in parts for m in p["missed"]]}


def _play(policy: Policy, games: list[AimGame], seeds: list[int], sample_seed: int,
          charge: Callable[[float], int]) -> dict[str, Any]:
    """The games as one batch; ``charge(ms)`` is the frames a decision that took ``ms`` misses."""
    obs = np.stack([g.reset(seed=s)[0] for g, s in zip(games, seeds, strict=True)])
    steps = games[0].cfg.steps
    last = np.zeros((len(games), 3), np.float32)
    executed: list[list[np.ndarray]] = [[] for _ in games]
    trace = _Trace(games[0])
    t, decision, missed = 0, 0, []
    while t < steps:
        t0 = time.perf_counter()
        act = policy.sample(obs, n=1, seed=sample_seed * 1_000_003 + decision)[:, 0].astype(np.float32)
        k = charge((time.perf_counter() - t0) * 1e3)
        missed.append(k)
        decision += 1
        for a in [last] * k + [act]:
            if t >= steps:
                break
            for i, g in enumerate(games):
                g.step(a[i])
                executed[i].append(a[i])
            trace.record(t)
            t += 1
        last = act
        obs = np.stack([g._obs() for g in games])
    return {"actions": [np.asarray(e, np.float32) for e in executed], "infos": [g._info() for g in games],
            "trace": trace.arrays(), "decisions": decision, "missed": [float(np.mean(missed))] * len(games)}


class _Trace:
    """The first game's view angles at every step and a few of its frames (the episode figure)."""

    def __init__(self, game: AimGame) -> None:
        self.game, self.angles, self.frames, self.at = game, [], [], []

    def record(self, t: int) -> None:
        g = self.game
        self.angles.append((g.yaw, g.pitch, float(bool(g.enemies))))
        if t in TRACE_FRAMES:
            self.frames.append(g.frames[-1])
            self.at.append(t)

    def arrays(self) -> dict[str, np.ndarray]:
        h, w = self.game.cfg.height, self.game.cfg.width
        frames = np.stack(self.frames) if self.frames else np.zeros((0, 3, h, w), np.uint8)
        return {"angles": np.asarray(self.angles, np.float32), "frames": frames, "at": np.asarray(self.at)}


def window_metrics(actions: list[np.ndarray], reference: list[np.ndarray], seed: int = 0) -> dict[str, float]:
    """Action-window Wasserstein at ``WINDOWS`` by the subsample protocol, with each value's deviation."""
    from harness.metrics import action_window_wasserstein

    out: dict[str, float] = {}
    for w in WINDOWS:
        est = action_window_wasserstein(actions, reference, window=w, seed=seed, protocol="subsample")
        out[f"action_w_{w}"], out[f"action_w_{w}_sd"] = est.value, est.sd
    return out


@ENVS.register("aim-v0")
class AimEnv(Env):
    """The aim game from pixels: 4 frames of 96 x 54 RGB, mouse dx, dy and a click, fixed-rate play."""

    history = ad.HISTORY
    width, height = 96, 54
    obs_shape = (history, 3, height, width)
    action_dim = 3
    action_low = np.array([-30.0, -30.0, 0.0])
    action_high = np.array([30.0, 30.0, 1.0])
    action_kinds = ("continuous", "continuous", "binary")
    data_builder = ad.AimDataBuilder

    def __init__(self) -> None:
        register()
        self._data: ad.AimData | None = None
        self._validation: ad.AimData | None = None

    @staticmethod
    def n_tuples() -> int:
        return int(os.environ.get("HARNESS_AIM_TUPLES", ad.DEFAULT_TUPLES))

    def load_data(self, show_progress: bool = False) -> ad.AimData:
        if self._data is None:
            self._data, _ = ad.scripted(self.n_tuples(), ad.DEFAULT_SEED, self.width, self.height,
                                        quiet=not show_progress)
        return self._data

    def load_validation(self, show_progress: bool = False) -> ad.AimData:
        """Held-out episodes (another generator seed): a tenth of the training set's, at least 2."""
        if self._validation is None:
            episodes = self.validation_episodes()
            self._validation, _ = ad.scripted(0, ad.VALIDATION_SEED, self.width, self.height,
                                              quiet=not show_progress, desc="aim validation demonstrations",
                                              n_episodes=episodes)
        return self._validation

    def validation_episodes(self) -> int:
        return max(2, min(ad.VALIDATION_EPISODES, math.ceil(self.n_tuples() / 480 / 10)))

    def cached(self) -> tuple[ad.AimData, ad.AimData] | None:
        """The demonstrations and held-out episodes if they are on this machine (nothing is built)."""
        try:
            data = ad.load(ad.data_dir()
                           / ad.scripted_name(self.n_tuples(), ad.DEFAULT_SEED, self.width, self.height))
            held = ad.load(ad.data_dir() / ad.episodes_name(self.validation_episodes(), ad.VALIDATION_SEED,
                                                            self.width, self.height))
        except ad.DatasetError:
            return None
        return data, held

    def prepare(self) -> None:
        self.load_data(show_progress=True)
        self.load_validation(show_progress=True)

    @staticmethod
    def _dataset(data: ad.AimData) -> Dataset:
        return Dataset(data.name, FrameWindows(data.frames, data.starts, ad.HISTORY), data.actions,
                       data.fingerprint)

    def demonstrations(self) -> Dataset:
        return self._dataset(self.load_data())

    def validation(self) -> Dataset | None:
        return self._dataset(self.load_validation())

    @staticmethod
    def eval_seconds() -> float:
        """Game seconds of an evaluation episode: ``EVAL_EPISODE_SECONDS``, or
        ``$HARNESS_AIM_EPISODE_SECONDS`` (shorter episodes for quick checks: CI's smoke grid)."""
        return float(os.environ.get("HARNESS_AIM_EPISODE_SECONDS", EVAL_EPISODE_SECONDS))

    def games(self, n: int) -> list[AimGame]:
        return [AimGame(width=self.width, height=self.height, history=self.history,
                        episode_seconds=self.eval_seconds()) for _ in range(n)]

    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS, latency_ms: float | None = None) -> dict[str, float]:
        """``n_eval`` episodes at the fixed rate; ``latency_ms`` charges that latency instead of
        calibrating, ``options.realtime`` each decision's wall-clock time."""
        data = self.load_data()
        realtime = options.realtime
        t0 = time.perf_counter()
        if latency_ms is None and not realtime:
            latency_ms = calibrate(policy, self.validation().obs, seed)
        t_play = time.perf_counter()
        seeds = [EVAL_SEED + i for i in range(n_eval)]
        r = play(policy, self.games(n_eval), seeds, seed, latency_ms, realtime)
        t_metrics = time.perf_counter()
        infos = r["infos"]
        minutes = sum(i["game_seconds"] for i in infos) / 60
        hits = sum(i["head_hits"] + i["body_hits"] for i in infos)
        metrics = {
            "kills_per_minute": float(np.mean([i["kills_per_minute"] for i in infos])),
            "accuracy": hits / max(sum(i["shots"] for i in infos), 1),
            "head_share": sum(i["head_hits"] for i in infos) / max(hits, 1),
            "hurts_per_minute": sum(i["hurts"] for i in infos) / minutes,
            "frames_missed": float(np.mean(r["missed"])),
            "episode_seconds": self.eval_seconds(),
            "realtime": float(realtime),
        } | ({"latency_ms": latency_ms} if latency_ms is not None else {})
        metrics |= window_metrics(r["actions"], data.episode_actions())
        artifact_dir.mkdir(parents=True, exist_ok=True)
        lengths = np.array([len(a) for a in r["actions"]])
        np.savez_compressed(artifact_dir / "rollouts.npz", actions=np.concatenate(r["actions"]),
                            lengths=lengths, seeds=np.array(seeds), trace_angles=r["trace"]["angles"],
                            trace_frames=r["trace"]["frames"], trace_at=r["trace"]["at"])
        (artifact_dir / "rollouts.json").write_text(json.dumps({
            "frame_ms": FRAME_MS, "latency_ms": latency_ms, "realtime": realtime, "decisions": r["decisions"],
            "episode_seconds": self.eval_seconds(),
            "episodes": [{"seed": s, **{k: float(v) for k, v in i.items()}}
                         for s, i in zip(seeds, infos, strict=True)]},
            indent=0))
        t_end = time.perf_counter()
        return metrics | {"eval/calibration_seconds": t_play - t0, "eval/play_seconds": t_metrics - t_play,
                          "metrics/seconds": t_end - t_metrics}

    def eval_protocol(self, options: RunOptions = NO_OPTIONS) -> str:
        return (f"fixed rate {FRAME_MS:g} ms, {'wall-clock' if options.realtime else 'calibrated'} latency, "
                "action W subsample")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "frame_ms": FRAME_MS, "eval_episode_seconds": self.eval_seconds(),
                "windows": list(WINDOWS)}

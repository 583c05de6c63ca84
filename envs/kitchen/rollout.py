"""Batched kitchen rollouts: one policy call per step for every live episode.

Two ways to step the batch: in-process (one simulator with a slot per episode) or in worker
processes (each holds a share of the slots). Rollout ``i`` always resets with seed
``ROLLOUT_SEED_BASE + i``, so every method meets the same initial conditions, whichever way.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.kitchen.tasks import ACTION_DIM, EPISODE_STEPS, STATE_DIM

ROLLOUT_SEED_BASE = 1_000_000


class InProcessBatch:
    """All episodes on one simulator, stepped one after the other."""

    def __init__(self, n: int) -> None:
        from envs.kitchen.sim import KitchenSim

        self.n = n
        self.sim = KitchenSim(slots=n)

    def reset(self, seeds: np.ndarray) -> np.ndarray:
        return np.stack([self.sim.reset(int(s), slot=i) for i, s in enumerate(seeds)])

    def step(self, actions: np.ndarray) -> np.ndarray:
        return np.stack([self.sim.step(a, slot=i) for i, a in enumerate(actions)])

    def completions(self) -> list[list[tuple[str, int]]]:
        return [self.sim.slot_completions(i) for i in range(self.n)]

    def close(self) -> None:
        pass


def _worker(conn: Any, n: int) -> None:
    batch = InProcessBatch(n)
    while True:
        cmd, arg = conn.recv()
        if cmd == "reset":
            conn.send(batch.reset(arg))
        elif cmd == "step":
            conn.send(batch.step(arg))
        elif cmd == "completions":
            conn.send(batch.completions())
        else:
            conn.close()
            return


class ProcessBatch:
    """Episodes split over ``workers`` processes, stepped in parallel."""

    def __init__(self, n: int, workers: int) -> None:
        ctx = mp.get_context("spawn")
        self.parts = np.array_split(np.arange(n), workers)
        self.conns, self.procs = [], []
        for part in self.parts:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, len(part)), daemon=True)
            p.start()
            self.conns.append(parent)
            self.procs.append(p)

    def _all(self, cmd: str, arrays: np.ndarray | None = None) -> list[Any]:
        for c, part in zip(self.conns, self.parts, strict=True):
            c.send((cmd, None if arrays is None else arrays[part]))
        return [c.recv() for c in self.conns]

    def reset(self, seeds: np.ndarray) -> np.ndarray:
        return np.concatenate(self._all("reset", seeds))

    def step(self, actions: np.ndarray) -> np.ndarray:
        return np.concatenate(self._all("step", actions))

    def completions(self) -> list[list[tuple[str, int]]]:
        return [c for part in self._all("completions") for c in part]

    def close(self) -> None:
        for c in self.conns:
            c.send(("close", None))
        for p in self.procs:
            p.join(timeout=10)


def make_batch(n: int, workers: int = 0) -> InProcessBatch | ProcessBatch:
    """``n`` episodes in this process, or over ``workers`` processes (never more processes than episodes)."""
    workers = min(workers, n)
    return ProcessBatch(n, workers) if workers > 1 else InProcessBatch(n)


@dataclass
class Rollouts:
    """What ``n`` episodes did: reset seeds, states (n, steps + 1, 30), actions (n, steps, 9), completions."""

    seeds: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    completions: list[list[tuple[str, int]]]
    seconds: dict[str, float]

    @property
    def tasks_completed(self) -> np.ndarray:
        return np.array([len(c) for c in self.completions])


def with_history(window: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Shift a (n, k, d) history window by one step and append ``state`` (n, d)."""
    return np.concatenate([window[:, 1:], state[:, None]], axis=1)


def rollout(act: Callable[[np.ndarray, int], np.ndarray], n: int, history: int = 2,
            steps: int = EPISODE_STEPS, workers: int = 0,
            progress: Callable[[int, int], None] | None = None) -> Rollouts:
    """Run ``n`` episodes of ``steps`` steps; ``act(obs (n, history, 30), step) -> actions (n, 9)``.

    The first observation's history repeats the initial state (as the training windows do).
    """
    seeds = ROLLOUT_SEED_BASE + np.arange(n)
    t0 = time.perf_counter()
    batch = make_batch(n, workers)
    t_policy = t_env = 0.0
    try:
        t = time.perf_counter()
        s = batch.reset(seeds)
        t_env += time.perf_counter() - t
        states = np.empty((n, steps + 1, STATE_DIM))
        actions = np.empty((n, steps, ACTION_DIM))
        states[:, 0] = s
        window = np.repeat(s[:, None], history, axis=1)
        for k in range(steps):
            t = time.perf_counter()
            a = np.clip(np.asarray(act(window.astype(np.float32), k),
                                   dtype=np.float64).reshape(n, ACTION_DIM), -1, 1)
            t_policy += time.perf_counter() - t
            t = time.perf_counter()
            s = batch.step(a)
            t_env += time.perf_counter() - t
            actions[:, k], states[:, k + 1] = a, s
            window = with_history(window, s)
            if progress:
                progress(k + 1, steps)
        completions = batch.completions()
    finally:
        batch.close()
    total = time.perf_counter() - t0
    return Rollouts(seeds, states, actions, completions, {"policy": t_policy, "env": t_env, "total": total})

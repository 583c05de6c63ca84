"""Small kitchen demonstration files in the layouts the importers read (made by the tests, never
downloaded)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from envs.kitchen.dataset import KitchenData
from envs.kitchen.importers import TASK_COLUMNS, TASK_GOALS


def episode_states(steps: int, rng: np.random.Generator, tasks: tuple[str, ...] = ("microwave", "kettle")
                   ) -> np.ndarray:
    """(steps, 30) states near the initial pose whose listed tasks reach their goals in order."""
    s = rng.normal(0, 0.01, (steps, 30))
    s[:, 23:30] = [-0.27, 0.35, 1.62, 1.0, 0.0, 0.0, 0.0]  # the kettle where it starts
    for k, task in enumerate(tasks):
        at = (k + 1) * steps // (len(tasks) + 1)
        s[at:, TASK_COLUMNS[task]] = TASK_GOALS[task]
    return s


def store_arrays(lengths: tuple[int, ...] = (5, 3)) -> dict[str, np.ndarray]:
    """The arrays of a small kitchen dataset as the store holds them (random states; two task sequences)."""
    rng = np.random.default_rng(0)
    t = sum(lengths)
    return {"states": rng.normal(size=(t, 30)), "actions": rng.uniform(-1, 1, (t, 9)),
            "lengths": np.array(lengths, dtype=np.int64),
            "sequences": np.array([[0, 1, 2, 3], [1, 0, -1, -1]], dtype=np.int8)[:len(lengths)],
            "steps": np.array([[3, 4, 5, 5], [2, 3, -1, -1]], dtype=np.int32)[:len(lengths)],
            "reset_seeds": np.arange(len(lengths), dtype=np.int64)}


def obs60(states: np.ndarray) -> np.ndarray:
    """The D4RL / relay 60-d observation: the 30-d state, then a 30-d goal."""
    return np.concatenate([states, np.full((len(states), 30), 7.0)], axis=1)


def obs59(states: np.ndarray) -> np.ndarray:
    """FrankaKitchen-v1's 59-d observation: robot qpos, robot qvel, object qpos, object qvel."""
    return np.concatenate([states[:, :9], np.full((len(states), 9), 5.0), states[:, 9:],
                           np.full((len(states), 20), 5.0)], axis=1)  # object qvel: 20 (the free joint has 6)


def write_relay(root: Path, demos: int = 3, steps: int = 40, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    obs = np.zeros((demos, steps, 60))
    act = np.zeros((demos, steps, 9))
    mask = np.zeros((demos, steps))
    for i in range(demos):
        n = steps - 3 * i
        obs[i, :n] = obs60(episode_states(n, rng))
        act[i, :n] = rng.uniform(-1, 1, (n, 9))
        mask[i, :n] = 1
    np.save(root / "observations_seq.npy", obs)
    np.save(root / "actions_seq.npy", act)
    np.save(root / "existence_mask.npy", mask)
    return root


def write_d4rl(path: Path, lengths: tuple[int, ...] = (30, 25), seed: int = 0) -> Path:
    import h5py

    rng = np.random.default_rng(seed)
    states = [episode_states(n, rng) for n in lengths]
    ends = np.concatenate([np.eye(1, n, n - 1)[0] for n in lengths])
    with h5py.File(path, "w") as f:
        f["observations"] = obs60(np.concatenate(states))
        f["actions"] = rng.uniform(-1, 1, (sum(lengths), 9))
        f["terminals"] = np.zeros(sum(lengths))
        f["timeouts"] = ends
    return path


def write_minari(path: Path, lengths: tuple[int, ...] = (20, 26), seed: int = 0) -> Path:
    import h5py

    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as f:
        for k, n in enumerate(lengths):
            g = f.create_group(f"episode_{k}")
            o = g.create_group("observations")
            o["observation"] = obs59(episode_states(n + 1, rng))
            g["actions"] = rng.uniform(-1, 1, (n, 9))
    return path


@dataclasses.dataclass(frozen=True)
class FailingKitchenData(KitchenData):
    """Kitchen demonstrations whose episodes ``fail_on`` raise when read: a reference draw holding one fails
    (in a worker process too, which imports this module)."""

    fail_on: frozenset[int] = frozenset()

    def episode(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if int(i) in self.fail_on:
            raise RuntimeError(f"demonstration {i} fails on purpose")
        return super().episode(i)

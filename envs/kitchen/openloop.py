"""Open-loop diagnosis: a trained model's sampled actions on held-out demonstration windows, against the
demonstrator's actions there.

It separates "the model's samples are timid" (small or pulled-in actions where the demonstrator's are large)
from "the rollout drifts into states the model never saw" (samples like the demonstrator's on its own states,
yet rollouts that go wrong). On ``WINDOWS`` windows of the validation demonstrations (a fixed draw), one
sample each, clipped into the action box as a rollout executes it:

- ``openloop/mean_abs``: the mean |a| over the samples' components (``openloop/demo_mean_abs``: the
  demonstrator's on the same windows);
- ``openloop/at_bounds``: the share of components at the action box's bounds
  (``envs.kitchen.scoring.at_bounds``) (``openloop/demo_at_bounds``);
- ``openloop/w1``: the 1-D Wasserstein distance between the sampled and the demonstrator's values of each
  action dimension (POT), averaged over the dimensions;
- ``openloop/mode_error``: the mean distance from a sample to the nearest of the actions the demonstrations
  take at the ``NEIGHBOURS`` training windows nearest its window (each a mode there: a multimodal policy is
  not charged for choosing another demonstrated mode); ``openloop/demo_mode_error`` is the held-out
  demonstrator's own, the floor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.kitchen.scoring import at_bounds
from harness.api import Dataset

WINDOWS = 512
NEIGHBOURS = 8
SEED = 20231


def draw(n: int, k: int = WINDOWS) -> np.ndarray:
    """The fixed draw of ``k`` windows out of ``n`` (sorted)."""
    if n <= k:
        return np.arange(n)
    return np.sort(np.random.default_rng(SEED).choice(n, k, replace=False))


class OpenLoop:
    """What the diagnosis compares against, computed once per (training, held-out) pair of datasets."""

    def __init__(self, train: Dataset, held_out: Dataset, low: np.ndarray, high: np.ndarray) -> None:
        from sklearn.neighbors import NearestNeighbors

        idx = draw(len(held_out))
        self.obs = np.asarray(held_out.obs[idx], dtype=np.float32)
        self.actions = np.asarray(held_out.actions[idx], dtype=np.float64)
        self.low, self.high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        flat = np.asarray(train.obs, dtype=np.float64).reshape(len(train), -1)
        self.mean, self.std = flat.mean(0), flat.std(0) + 1e-3
        nn = NearestNeighbors(n_neighbors=NEIGHBOURS).fit((flat - self.mean) / self.std)
        _, near = nn.kneighbors((self.obs.reshape(len(idx), -1) - self.mean) / self.std)
        #: (windows, NEIGHBOURS, action_dim): the demonstrated actions at each window's nearest training
        #: windows
        self.modes = np.asarray(train.actions, dtype=np.float64)[near]

    def scores(self, sampled: np.ndarray) -> dict[str, float]:
        """The diagnosis of ``sampled`` (one action per window, in the draw's order), clipped into the action
        box as a rollout executes them."""
        import ot

        a = np.clip(np.asarray(sampled, dtype=np.float64), self.low, self.high)
        d = self.actions
        out = {"openloop/mean_abs": float(np.abs(a).mean()),
               "openloop/demo_mean_abs": float(np.abs(d).mean()),
               "openloop/at_bounds": at_bounds(a, self.low, self.high),
               "openloop/demo_at_bounds": at_bounds(d, self.low, self.high),
               "openloop/w1": float(np.mean([ot.wasserstein_1d(a[:, j], d[:, j], p=1)
                                             for j in range(a.shape[1])])),
               "openloop/mode_error": self._mode_error(a), "openloop/demo_mode_error": self._mode_error(d)}
        return out

    def _mode_error(self, a: np.ndarray) -> float:
        return float(np.linalg.norm(self.modes - a[:, None], axis=-1).min(axis=1).mean())


def diagnose(policy: Any, ref: OpenLoop, seed: int) -> dict[str, float]:
    """Sample ``policy`` once on each window of ``ref`` and score the samples."""
    return ref.scores(policy.sample(ref.obs, n=1, seed=seed)[:, 0])

"""Timing envs: another env's shapes with random demonstrations, scored by how fast a policy samples.

``timing-kitchen-v0`` has the kitchen's observation (a history of 2 30-d states) and 9-d action, and as
many training pairs as the kitchen's default demonstration set, so an epoch here is a kitchen epoch.
Timing does not depend on the values, so the demonstrations are seeded random numbers (nothing to
build or simulate). ``evaluate`` times ``n_eval`` calls of the policy at batch 1, one action each, after
``WARMUP_CALLS`` untimed ones; the environment is not involved.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from harness.api import NO_OPTIONS, Dataset, Env, Policy, RunOptions, fingerprint
from harness.registry import ENVS
from harness.timing import WARMUP_CALLS, time_sampling

#: 2: actions squashed without np.tanh (the same bytes on every CPU)
GENERATOR_VERSION = "timing-random-2"
#: training pairs of the kitchen's default demonstration set (566 demonstrations, history 2)
KITCHEN_PAIRS = 130_876


@ENVS.register("timing-kitchen-v0")
class KitchenTimingEnv(Env):
    """The kitchen's shapes and epoch size, random demonstrations; scores sampling time per action."""

    obs_shape = (2, 30)
    action_dim = 9
    action_low = -np.ones(9)
    action_high = np.ones(9)
    n_pairs = KITCHEN_PAIRS

    def __init__(self) -> None:
        self._data: Dataset | None = None

    def demonstrations(self) -> Dataset:
        if self._data is None:
            rng = np.random.default_rng(0)
            obs = rng.normal(size=(self.n_pairs, *self.obs_shape)).astype(np.float32)
            # squashed into (-1, 1) by x / sqrt(1 + x^2): np.tanh has other implementations on AVX-512 CPUs,
            # and the data must be the same bytes on every machine
            z = rng.normal(size=(self.n_pairs, self.action_dim))
            acts = (z / np.sqrt(1.0 + z * z)).astype(np.float32)
            self._data = Dataset(f"random-kitchen-shaped-{self.n_pairs}", obs, acts,
                                 fingerprint(obs, acts, salt=GENERATOR_VERSION))
        return self._data

    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        return time_sampling(policy, self.demonstrations().obs, n_eval, seed, artifact_dir)

    def per_rollout(self, artifact: Any) -> dict[str, np.ndarray]:
        """Each timed call's ms (``timing.json``): the samples behind ``sampling_ms_mean``'s interval."""
        path = artifact("timing.json")
        if path is None:
            return {}
        return {"sampling_ms_mean": np.asarray(json.loads(Path(path).read_text())["ms_per_call"],
                                               dtype=np.float64)}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "pairs": self.n_pairs, "warmup_calls": WARMUP_CALLS}

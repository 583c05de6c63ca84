"""Timing envs: another env's shapes with random demonstrations, scored by how fast a policy samples.

``timing-kitchen-v0`` has the kitchen's observation (a history of 2 30-d states) and 9-d action, and as
many training pairs as the kitchen's default demonstration set, so an epoch here is a kitchen epoch.
Timing does not depend on the values, so the demonstrations are seeded random numbers (nothing to
build or simulate). ``evaluate`` times ``n_eval`` calls of the policy at batch 1, one action each, after
``WARMUP_CALLS`` untimed ones; the environment is not involved.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from harness.api import Dataset, Env, Policy, fingerprint
from harness.registry import ENVS

#: training pairs of the kitchen's default demonstration set (566 demonstrations, history 2)
KITCHEN_PAIRS = 130_876
#: sampling calls made before the timed ones (allocator, kernel selection, a folded head's first build)
WARMUP_CALLS = 5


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
            acts = np.tanh(rng.normal(size=(self.n_pairs, self.action_dim))).astype(np.float32)
            self._data = Dataset(f"random-kitchen-shaped-{self.n_pairs}", obs, acts, fingerprint(obs, acts))
        return self._data

    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path) -> dict[str, float]:
        obs = self.demonstrations().obs
        for i in range(WARMUP_CALLS):
            policy.sample(obs[i : i + 1], n=1, seed=seed + i)
        ms = []
        for i in range(n_eval):
            o = obs[WARMUP_CALLS + i : WARMUP_CALLS + i + 1]
            t0 = time.perf_counter()
            policy.sample(o, n=1, seed=seed + WARMUP_CALLS + i)
            ms.append((time.perf_counter() - t0) * 1e3)
        artifact_dir.mkdir(parents=True, exist_ok=True)
        (artifact_dir / "timing.json").write_text(json.dumps({
            "batch": 1, "warmup_calls": WARMUP_CALLS, "ms_per_call": ms, "threads": torch.get_num_threads()}))
        median = float(np.median(ms))
        return {"sampling_ms": median, "sampling_ms_mean": float(np.mean(ms)),
                "sampling_ms_p90": float(np.percentile(ms, 90)), "max_hz": 1000.0 / median,
                "timing/calls": float(n_eval)}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "pairs": self.n_pairs, "warmup_calls": WARMUP_CALLS}

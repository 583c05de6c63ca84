"""Sampling time per action at batch 1: what a policy costs when it acts in real time.

``time_sampling`` makes ``WARMUP_CALLS`` untimed calls (allocator, kernel selection, a folded head's or a
graph's first build), then times ``calls`` calls of one observation and one action each; the environment is
not involved. Used by the timing suites' env and by any suite that sets ``Suite.time_actions``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from harness.api import Policy

#: sampling calls made before the timed ones
WARMUP_CALLS = 5


def time_sampling(policy: Policy, obs: np.ndarray, calls: int, seed: int,
                  artifact_dir: Path | None = None) -> dict[str, float]:
    """Median, mean and 90th percentile ms per call at batch 1 over ``calls`` calls (observations taken in
    order from ``obs``, wrapping round), and the max rate in Hz; the raw times go to ``timing.json``."""
    if calls < 1 or len(obs) == 0:
        raise ValueError(f"time_sampling needs at least one call and one observation, not {calls} and "
                         f"{len(obs)}")
    for i in range(WARMUP_CALLS):
        j = i % len(obs)
        policy.sample(obs[j : j + 1], n=1, seed=seed + i)
    ms = []
    for i in range(calls):
        j = (WARMUP_CALLS + i) % len(obs)
        o = obs[j : j + 1]
        t0 = time.perf_counter()
        policy.sample(o, n=1, seed=seed + WARMUP_CALLS + i)
        ms.append((time.perf_counter() - t0) * 1e3)
    if artifact_dir is not None:
        artifact_dir.mkdir(parents=True, exist_ok=True)
        (artifact_dir / "timing.json").write_text(json.dumps({
            "batch": 1, "warmup_calls": WARMUP_CALLS, "ms_per_call": ms, "threads": torch.get_num_threads()}))
    median = float(np.median(ms))
    return {"sampling_ms": median, "sampling_ms_mean": float(np.mean(ms)),
            "sampling_ms_p90": float(np.percentile(ms, 90)), "max_hz": 1000.0 / median,
            "timing/calls": float(calls)}

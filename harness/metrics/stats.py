"""Summary statistics over training seeds, the stratified bootstrap over seeds and rollouts, and the
percentile interval of bootstrap statistics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def mean_se(values: np.ndarray | list[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value); NaNs (blank cells) are left out."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se


def percentile_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The central ``level`` interval of bootstrap statistics ``values`` (the percentile bootstrap)."""
    lo, hi = np.percentile(values, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_means(per_run: Sequence[np.ndarray], rng: np.random.Generator, n: int,
                    per_rollout: bool = True) -> np.ndarray:
    """``n`` stratified bootstrap means of a cell: its training seeds drawn with replacement and, with
    ``per_rollout``, each drawn seed's rollouts drawn with replacement (afresh each time a seed is drawn);
    the statistic is the mean over the drawn seeds of their means. Without ``per_rollout`` each run holds
    one value and only the seeds are drawn."""
    k = len(per_run)
    picks = rng.integers(k, size=(n, k))
    if not per_rollout:
        return np.array([float(np.asarray(r).ravel()[0]) for r in per_run])[picks].mean(axis=1)
    total = np.zeros(n)
    for i in range(k):
        for j, x in enumerate(per_run):
            rows = np.flatnonzero(picks[:, i] == j)
            if len(rows):
                total[rows] += x[rng.integers(len(x), size=(len(rows), len(x)))].mean(axis=1)
    return total / k

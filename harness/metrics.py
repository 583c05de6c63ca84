"""Metric functions on arrays; no dependency on any environment."""

from __future__ import annotations

import numpy as np


def wasserstein_points(x: np.ndarray, y: np.ndarray) -> float:
    """Exact earth mover's distance (W1, Euclidean ground cost, uniform weights) via POT.

    Raises when the network-simplex solver stops before optimality, so a number this
    returns is always the exact optimum.
    """
    import ot

    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    cost = ot.dist(x, y, metric="euclidean")
    a = np.full(len(x), 1.0 / len(x))
    b = np.full(len(y), 1.0 / len(y))
    value, log = ot.emd2(a, b, cost, numItermax=max(100_000, 50 * len(x) * len(y)), log=True)
    if log.get("result_code", 1) != 1:
        raise RuntimeError(f"EMD solver did not converge: {log.get('warning')}")
    return float(value)


def mean_se(values: np.ndarray | list[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se

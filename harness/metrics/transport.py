"""Earth mover's distances between point clouds (uniform weights, Euclidean ground cost).

``emd_exact`` solves the transport problem exactly with POT's network simplex and never returns
a value from a run that stopped early: POT's default iteration cap (100000) silently stops
before optimality from about 4000 x 4000 points (result code 3, a warning only, 0.5-2% off),
so the cap here grows with the problem, an unconverged run is retried with a 10x larger cap,
and a second failure raises.

An exact solve needs the full cost matrix: 8000 x 8000 points took about 60 s and 3 GB here,
so the paper's sizes (28,000 rollout states against 130,000 demonstration states) are out of
reach. ``state_wasserstein`` then follows a fixed protocol: exact EMD between fixed-seed
subsamples of ``sample_size`` points drawn without replacement from each side, ``repeats``
times, reporting the mean and the standard deviation over repeats. A subsample's EMD is
biased upwards against the full sets' (an empirical measure of n points sits further from any
other measure than the measure itself; in 30-d the bias shrinks slowly with n), so values are
comparable only at the same protocol. Its error against the exact value at the largest exact
size is measured by ``benchmarks/test_metrics_speed.py`` and stated in the README.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the protocol's defaults (README, "Kitchen metrics")
SAMPLE_SIZE = 2000
REPEATS = 5


class SolverError(RuntimeError):
    """The exact transport solver stopped before optimality even with a raised iteration cap."""


def emd_exact(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> float:
    """Exact optimal-transport cost between weights ``a`` and ``b`` under ``cost`` (POT ``emd2``)."""
    import ot

    cap = max(100_000, 50 * cost.size)
    for attempt in range(2):
        value, log = ot.emd2(a, b, cost, numItermax=cap, log=True)
        if log.get("result_code") == 1:  # OPTIMAL
            return float(value)
        cap *= 10
    raise SolverError(f"EMD on a {cost.shape[0]} x {cost.shape[1]} problem did not converge "
                      f"(result code {log.get('result_code')}: {log.get('warning')})")


def wasserstein_points(x: np.ndarray, y: np.ndarray) -> float:
    """Exact W1 between two point clouds with uniform weights (the full cost matrix is built)."""
    import ot

    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    cost = ot.dist(x, y, metric="euclidean")
    return emd_exact(np.full(len(x), 1.0 / len(x)), np.full(len(y), 1.0 / len(y)), cost)


@dataclass(frozen=True)
class Estimate:
    """A Wasserstein value: exact (``sd`` 0, one repeat) or the subsample protocol's mean and spread."""

    value: float
    sd: float
    exact: bool
    sample_size: int
    repeats: int


def state_wasserstein(x: np.ndarray, y: np.ndarray, sample_size: int = SAMPLE_SIZE, repeats: int = REPEATS,
                      seed: int = 0) -> Estimate:
    """EMD between point sets ``x`` and ``y`` (rows are points): exact when both have at most
    ``sample_size`` points, else the subsample protocol (module docstring)."""
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    if len(x) == 0 or len(y) == 0:
        raise ValueError("state_wasserstein needs at least one point on each side")
    if len(x) <= sample_size and len(y) <= sample_size:
        return Estimate(wasserstein_points(x, y), 0.0, True, max(len(x), len(y)), 1)
    values = []
    for r in range(repeats):
        rng = np.random.default_rng([seed, r])
        xs = x[rng.choice(len(x), min(sample_size, len(x)), replace=False)]
        ys = y[rng.choice(len(y), min(sample_size, len(y)), replace=False)]
        values.append(wasserstein_points(xs, ys))
    v = np.asarray(values)
    return Estimate(float(v.mean()), float(v.std(ddof=1)) if repeats > 1 else 0.0, False, sample_size, repeats)


def windows(episodes: list[np.ndarray] | np.ndarray, window: int) -> np.ndarray:
    """Every run of ``window`` consecutive actions inside an episode, concatenated into one vector."""
    out = []
    for ep in episodes:
        ep = np.asarray(ep, dtype=np.float64).reshape(len(ep), -1)
        if len(ep) >= window:
            w = np.lib.stride_tricks.sliding_window_view(ep, window, axis=0)  # (T - window + 1, d, window)
            out.append(w.transpose(0, 2, 1).reshape(len(w), -1))
    if not out:
        raise ValueError(f"no episode has {window} actions")
    return np.concatenate(out)


def action_window_wasserstein(actions: list[np.ndarray] | np.ndarray, reference: list[np.ndarray] | np.ndarray,
                              window: int, sample_size: int = SAMPLE_SIZE, repeats: int = REPEATS,
                              seed: int = 0) -> Estimate:
    """EMD between the ``window``-step action windows of two sets of episodes (the aim suite's
    1x / 16x / 32x metric): each window is its actions concatenated in order."""
    if window < 1:
        raise ValueError(f"window must be at least 1, not {window}")
    return state_wasserstein(windows(actions, window), windows(reference, window), sample_size, repeats, seed)

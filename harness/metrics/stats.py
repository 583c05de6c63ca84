"""Summary statistics over training seeds."""

from __future__ import annotations

import numpy as np


def mean_se(values: np.ndarray | list[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value); NaNs (blank cells) are left out."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    se = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se

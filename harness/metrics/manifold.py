"""Density and coverage (Naeem et al. 2020, "Reliable Fidelity and Diversity Metrics for
Generative Models"), by nearest-neighbour search.

With real points r_1..r_N, fake points f_1..f_M and R_j the distance from r_j to its k-th
nearest other real point:

    density  = 1 / (k M) * sum_j sum_i 1[ ||f_i - r_j|| < R_j ]
    coverage = 1 / N     * sum_j       1[ min_i ||f_i - r_j|| < R_j ]

These are the authors' definitions (the ``prdc`` package, which this module matches on inputs
it can handle: a test compares them, ties included). ``prdc`` builds the full real x real and
real x fake distance matrices; here the radii come from a k-d tree's k-nearest-neighbour query
and, since both sums run over real points, one radius query of each real point against a
k-d tree of the fake points counts the fake points inside its ball: memory grows with the
point counts, not their product, so 130,000 real x 28,000 fake states take seconds.
"""

from __future__ import annotations

import numpy as np


def knn_radii(real: np.ndarray, k: int = 10) -> np.ndarray:
    """Distance from each real point to its k-th nearest other real point (prdc's radii)."""
    from sklearn.neighbors import KDTree

    real = np.asarray(real, dtype=np.float64).reshape(len(real), -1)
    if len(real) <= k:
        raise ValueError(f"density/coverage with k={k} needs more than {k} real points, got {len(real)}")
    dist, _ = KDTree(real).query(real, k=k + 1)  # the point itself (or a duplicate) comes first, at 0
    return dist[:, k]


def density_coverage(real: np.ndarray, fake: np.ndarray, k: int = 10,
                     radii: np.ndarray | None = None) -> tuple[float, float]:
    """(density, coverage) of ``fake`` against ``real``; ``radii`` = ``knn_radii(real, k)`` if precomputed."""
    from sklearn.neighbors import KDTree

    real = np.asarray(real, dtype=np.float64).reshape(len(real), -1)
    fake = np.asarray(fake, dtype=np.float64).reshape(len(fake), -1)
    if radii is None:
        radii = knn_radii(real, k)
    if len(radii) != len(real):
        raise ValueError(f"radii has {len(radii)} entries for {len(real)} real points")
    # the tree counts points at distance <= r; the definition is strict (< R): query just below R
    counts = KDTree(fake).query_radius(real, r=np.nextafter(radii, -np.inf), count_only=True)
    return float(counts.sum() / (k * len(fake))), float((counts > 0).mean())

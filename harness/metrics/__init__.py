"""Metric functions on arrays, with no dependency on any environment.

- ``stats``: mean and standard error over seeds;
- ``transport``: exact earth mover's distances (POT) and the subsample protocol for sizes
  beyond an exact solve (state and action-window Wasserstein);
- ``tasks``: tasks completed, first-task shares, the tasks and time Wasserstein distances;
- ``manifold``: density and coverage (Naeem et al. 2020) by nearest-neighbour search.
"""

from harness.metrics.manifold import density_coverage, knn_radii
from harness.metrics.stats import bootstrap_means, mean_se, percentile_interval
from harness.metrics.tasks import (
    first_task_shares,
    levenshtein,
    mean_tasks,
    tasks_at_least,
    tasks_wasserstein,
    tasks_wasserstein_counts,
    time_wasserstein,
)
from harness.metrics.transport import (
    Estimate,
    action_window_wasserstein,
    emd_exact,
    state_wasserstein,
    wasserstein_points,
)

__all__ = [
    "Estimate", "action_window_wasserstein", "bootstrap_means", "density_coverage", "emd_exact",
    "first_task_shares", "knn_radii", "levenshtein", "mean_se", "mean_tasks", "percentile_interval",
    "state_wasserstein", "tasks_at_least", "tasks_wasserstein",
    "tasks_wasserstein_counts", "time_wasserstein", "wasserstein_points",
]

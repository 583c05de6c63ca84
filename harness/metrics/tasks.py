"""Task-completion metrics of episodes that complete named tasks in order.

An episode is described by its completed tasks in order (a sequence of hashable names) and the
step at which each completed (counted from the episode's first action, 0-based).

- ``tasks_at_least(sequences, n)``: share of episodes that completed at least ``n`` tasks;
- ``mean_tasks``: mean number of tasks completed per episode;
- ``first_task_shares``: share of episodes whose first completed task is each name ("none":
  no task completed);
- ``tasks_wasserstein``: optimal transport between the empirical distributions of completed
  task sequences, with the **Levenshtein edit distance** between two sequences as ground metric
  (insert, delete or substitute one task: cost 1). Two rollouts that did the same tasks in the
  same order are at 0; a rollout that stopped after 2 of a demonstration's 4 tasks is at 2; one
  that swapped the order of two tasks is at 2. The paper does not state its ground metric;
  this one is ours.
- ``tasks_wasserstein_counts``: a reconstruction of the paper's "Tasks Wasserstein" ("how many
  times each different task sequence was completed during rollouts ... the Wasserstein distance is
  then computed between the resulting histogram, compared to the human distribution"; it gives no
  ground metric and no code). Bins: every sequence of ``n_tasks`` or more tasks seen on either side (a longer
  one is a bin of its own); the rollouts' histogram counts rollouts per bin, the demonstrations' is scaled to
  the rollouts' number; the value is scipy's 1-D ``wasserstein_distance`` between the two vectors of
  **counts** taken as samples (so it compares the shapes of the histograms, not which sequence is which).
  Rollouts with fewer tasks count in no bin; with none, the value is the demonstrations' mean count
  per bin (4.0 for 25 equally common sequences and 100 rollouts). It matches 14 of the paper's 16
  published values from their Tasks>=4 within about 0.25 (not K-Means's constant 5.25); ours above
  stays the metric the tables rank (this one is shown, not ranked).
- ``time_wasserstein``: for N = 1..4, the 1-D Wasserstein distance between the step at which
  the N-th task completed, over the episodes that completed N tasks, in rollouts and in
  demonstrations. Undefined (left out, a blank cell) when either side has no such episode;
  the mean over N = 1..4 is defined only when all four are.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence

import numpy as np

from harness.metrics.transport import emd_exact

TaskSequence = Sequence[Hashable]


def tasks_at_least(sequences: Sequence[TaskSequence], n: int) -> float:
    return float(np.mean([len(s) >= n for s in sequences]))


def mean_tasks(sequences: Sequence[TaskSequence]) -> float:
    return float(np.mean([len(s) for s in sequences]))


def first_task_shares(sequences: Sequence[TaskSequence], names: Sequence[Hashable]) -> dict[Hashable, float]:
    """Share of episodes whose first task is each of ``names``; "other" (a name not listed) and "none"."""
    firsts = Counter(s[0] if len(s) else "none" for s in sequences)
    listed = set(names)
    out = {name: firsts.get(name, 0) / len(sequences) for name in names}
    out["other"] = sum(c for k, c in firsts.items() if k not in listed and k != "none") / len(sequences)
    out["none"] = firsts.get("none", 0) / len(sequences)
    return out


def levenshtein(s: TaskSequence, t: TaskSequence) -> int:
    """Edit distance between two sequences (insertions, deletions and substitutions cost 1)."""
    prev = list(range(len(t) + 1))
    for i, a in enumerate(s, 1):
        cur = [i]
        for j, b in enumerate(t, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a != b)))
        prev = cur
    return prev[-1]


def tasks_wasserstein(rollout_sequences: Sequence[TaskSequence],
                      demo_sequences: Sequence[TaskSequence]) -> float:
    """Exact EMD between the two empirical distributions over task sequences (Levenshtein cost)."""
    if not rollout_sequences or not demo_sequences:
        raise ValueError("tasks_wasserstein needs at least one episode on each side")
    p, q = Counter(map(tuple, rollout_sequences)), Counter(map(tuple, demo_sequences))
    ps, qs = list(p), list(q)
    a = np.array([p[s] for s in ps], dtype=np.float64) / len(rollout_sequences)
    b = np.array([q[s] for s in qs], dtype=np.float64) / len(demo_sequences)
    cost = np.array([[levenshtein(s, t) for t in qs] for s in ps], dtype=np.float64)
    return emd_exact(a, b, cost)


def tasks_wasserstein_counts(rollout_sequences: Sequence[TaskSequence],
                             demo_sequences: Sequence[TaskSequence], n_tasks: int = 4) -> float:
    """The paper-style tasks Wasserstein over sequence counts (module docstring)."""
    from scipy.stats import wasserstein_distance

    if not rollout_sequences or not demo_sequences:
        raise ValueError("tasks_wasserstein_counts needs at least one episode on each side")
    rollouts = Counter(tuple(s) for s in rollout_sequences if len(s) >= n_tasks)
    demos = Counter(tuple(s) for s in demo_sequences if len(s) >= n_tasks)
    bins = sorted(set(rollouts) | set(demos), key=repr)
    if not bins:  # no episode on either side completed n_tasks: the histograms agree
        return 0.0
    scale = len(rollout_sequences) / len(demo_sequences)
    a = np.array([rollouts[b] for b in bins], dtype=np.float64)
    h = np.array([demos[b] * scale for b in bins], dtype=np.float64)
    return float(wasserstein_distance(a, h))


def time_wasserstein(rollout_steps: Sequence[Sequence[int]], demo_steps: Sequence[Sequence[int]],
                     max_tasks: int = 4) -> dict[str, float]:
    """{"1": W, ..., "4": W, "mean": W}: keys are left out where undefined (module docstring).

    ``*_steps[i]`` is the completion step of each task episode ``i`` completed, in order.
    """
    from scipy.stats import wasserstein_distance

    out: dict[str, float] = {}
    for n in range(1, max_tasks + 1):
        x = [s[n - 1] for s in rollout_steps if len(s) >= n]
        y = [s[n - 1] for s in demo_steps if len(s) >= n]
        if x and y:
            out[str(n)] = float(wasserstein_distance(x, y))
    if len(out) == max_tasks:
        out["mean"] = float(np.mean([out[str(n)] for n in range(1, max_tasks + 1)]))
    return out

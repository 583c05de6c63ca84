"""Kitchen scores: a rollout set against the demonstrations, with the metrics of ``harness.metrics``.

``score`` gives, for one evaluation (100 rollouts of 280 steps): tasks completed (mean, >= 1..5),
first-task shares, the tasks Wasserstein (Levenshtein ground metric), the time Wasserstein for
N = 1..4 and its mean, the state Wasserstein (subsample protocol of ``harness.metrics.transport``)
with its spread, and density and coverage (k = 10) of the rollout states against every
demonstration state. States are the 30-d state before each action (28,000 per evaluation).

``subsample_scores`` is the reference row "demonstrations sub-sampled": 100 demonstrations drawn
without replacement, 5 draws, each scored as if it were a method's rollouts. It is computed once
per dataset and cached beside it (``reference_scores.json``, keyed by the dataset fingerprint and
``SCORES_VERSION``); with the exact state Wasserstein (minutes a draw) the draws are scored one per core.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from envs.kitchen.dataset import KitchenData, data_dir
from envs.kitchen.tasks import EPISODE_STEPS, STATE_DIM, TASKS
from harness.device import available_cores, worker_threads
from harness.metrics import (
    density_coverage,
    first_task_shares,
    knn_radii,
    mean_tasks,
    state_wasserstein,
    tasks_at_least,
    tasks_wasserstein,
    tasks_wasserstein_counts,
    time_wasserstein,
)
from harness.metrics.transport import DENSE_PAIRS

#: bump when a score's definition changes (invalidates cached reference scores)
SCORES_VERSION = "kitchen-scores-2"  # 2: tasks_wasserstein_counts
K = 10
#: set (1.0) on a run whose state Wasserstein is exact at the full size (``harness rescore`` skips it)
EXACT_FLAG = "state_wasserstein_exact"
#: a run scored exactly at birth also keeps its values by the subsample protocol, as ``<metric>_subsample``
SUBSAMPLE = "_subsample"
SUBSAMPLE_DEMOS = 100
SUBSAMPLE_DRAWS = 5

Completions = Sequence[Sequence[tuple[str, int]]]


@dataclass
class Reference:
    """The demonstrations as the scores' reference; the k-NN radii are computed on first use."""

    data: KitchenData
    _radii: np.ndarray | None = field(default=None, repr=False)

    @property
    def states(self) -> np.ndarray:
        return self.data.states

    @property
    def sequences(self) -> list[tuple[str, ...]]:
        return self.data.task_sequences()

    @property
    def steps(self) -> list[list[int]]:
        return [[int(s) for s in row if s >= 0] for row in self.data.steps]

    @property
    def radii(self) -> np.ndarray:
        if self._radii is None:
            self._radii = knn_radii(self.data.states, K)
        return self._radii


_REFERENCES: dict[str, Reference] = {}


def reference(data: KitchenData) -> Reference:
    """One reference per dataset and process (its radii take seconds on 130,000 states)."""
    key = f"{data.name}:{data.fingerprint}"
    if key not in _REFERENCES:
        _REFERENCES[key] = Reference(data)
    return _REFERENCES[key]


def task_metrics(completions: Completions) -> dict[str, float]:
    """Tasks completed per episode (mean, share >= k for k = 1..5), the first-task shares and the mean step at
    which the first task was completed (``first_task_step``; an episode that completed none counts the
    episode's length, EPISODE_STEPS)."""
    seqs = [tuple(t for t, _ in c) for c in completions]
    out = {"tasks_mean": mean_tasks(seqs), "first_task_step": float(np.mean(first_steps(completions)))}
    out.update({f"tasks_ge_{k}": tasks_at_least(seqs, k) for k in range(1, 6)})
    shares = first_task_shares(seqs, TASKS)
    out.update({f"first/{t}": shares[t] for t in (*TASKS, "none")})
    return out


def first_steps(completions: Completions) -> np.ndarray:
    """Per episode, the step at which it completed its first task (EPISODE_STEPS where it completed none)."""
    return np.array([c[0][1] if c else EPISODE_STEPS for c in completions], dtype=np.float64)


def score(states: np.ndarray, completions: Completions, ref: Reference,
          protocol: str = "exact") -> dict[str, float]:
    """Every kitchen score of one set of episodes; ``states`` holds their states (any leading shape, 30-d);
    the state Wasserstein under ``protocol`` (``harness.metrics.transport``: exact, or subsample)."""
    t0 = time.perf_counter()
    seqs = [tuple(t for t, _ in c) for c in completions]
    out = task_metrics(completions)
    out["tasks_wasserstein"] = tasks_wasserstein(seqs, ref.sequences)
    out["tasks_wasserstein_counts"] = tasks_wasserstein_counts(seqs, ref.sequences)
    times = time_wasserstein([[s for _, s in c] for c in completions], ref.steps)
    out.update({("time_wasserstein" if k == "mean" else f"time_wasserstein/{k}"): v
                for k, v in times.items()})
    t1 = time.perf_counter()
    fake = np.asarray(states, dtype=np.float64).reshape(-1, STATE_DIM)
    out.update(state_w_metrics(fake, ref, protocol))
    t2 = time.perf_counter()
    if protocol == "exact":  # and by the subsample protocol: a table of runs not all exact yet shows these
        out.update({f"{k}{SUBSAMPLE}": v for k, v in state_w_metrics(fake, ref, "subsample").items()
                    if k != EXACT_FLAG})
    t3 = time.perf_counter()
    out["density"], out["coverage"] = density_coverage(ref.states, fake, K, radii=ref.radii)
    t4 = time.perf_counter()
    out.update({"metrics/tasks_seconds": t1 - t0, "metrics/state_wasserstein_seconds": t2 - t1,
                "metrics/density_coverage_seconds": t4 - t3, "metrics/seconds": t4 - t0})
    if protocol == "exact":
        out[f"metrics/state_wasserstein{SUBSAMPLE}_seconds"] = t3 - t2
    return out


def _draw_score(data: KitchenData, idx: np.ndarray, protocol: str) -> dict[str, float]:
    """One reference draw's scores: the demonstrations ``idx`` scored like a method's rollouts (in a worker
    process or this one)."""
    states = np.concatenate([data.episode(int(i))[0] for i in idx])
    return score(states, demo_completions(data, idx), reference(data), protocol)


def state_w_metrics(states: np.ndarray, ref: Reference, protocol: str = "exact") -> dict[str, float]:
    """The state Wasserstein of rollout states against every demonstration state: its value, spread (the
    subsample protocol's), certified error bound (``gap``; 0 for a dense exact solve) and whether it is
    exact."""
    sw = state_wasserstein(np.asarray(states, dtype=np.float64).reshape(-1, STATE_DIM), ref.states,
                           protocol=protocol)
    return {"state_wasserstein": sw.value, "state_wasserstein_sd": sw.sd, "state_wasserstein_gap": sw.gap,
            EXACT_FLAG: float(sw.exact)}


#: how near its bound an action component counts as at it: this share of the box's half-width
BOUND_MARGIN = 0.02


def at_bounds(a: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """The share of the components of actions ``a`` (rows) within ``BOUND_MARGIN`` of the box's half-width of
    its bounds."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    m = BOUND_MARGIN * (high - low) / 2
    return float(((a <= low + m) | (a >= high - m)).mean())


def rollout_actions(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict[str, float]:
    """What the rollouts' actions look like: the mean |a| over every component (``rollout/mean_abs_action``)
    and the share of components at the box's bounds (``rollout/at_bounds``, :func:`at_bounds`)."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, len(low))
    return {"rollout/mean_abs_action": float(np.abs(a).mean()), "rollout/at_bounds": at_bounds(a, low, high)}


def rollout_states(states: np.ndarray) -> np.ndarray:
    """The state before each of a rollout set's 280 actions: (n, 281, 30) -> (n * 280, 30)."""
    return states[:, :EPISODE_STEPS].reshape(-1, STATE_DIM)


def demo_completions(data: KitchenData, idx: np.ndarray) -> list[list[tuple[str, int]]]:
    return [[(TASKS[t], int(s)) for t, s in zip(data.sequences[i], data.steps[i], strict=True) if t >= 0]
            for i in idx]


def subsample_scores(data: KitchenData, n: int = SUBSAMPLE_DEMOS, draws: int = SUBSAMPLE_DRAWS, seed: int = 0,
                     cache: bool = True, protocol: str = "subsample", workers: int | None = None
                     ) -> list[dict[str, float]]:
    """The reference row: ``draws`` fixed-seed draws of ``n`` demonstrations (without replacement),
    each scored against the whole set like a method's rollouts; cached beside the dataset. ``workers``
    processes score the draws (by default one per core where the state Wasserstein is an exact
    column-generation solve, minutes a draw, else none: this process). With ``cache``, each draw is kept
    as it finishes (``<cache>.partial.json``), so a computation stopped part way goes on from its scored
    draws."""
    key, path, partial = _row_cache(data, n, draws, seed, protocol)
    done: dict[int, dict[str, float]] = {}
    if cache:
        whole, done = _cached(key, path, partial, draws)
        if whole is not None:
            return whole
    n = min(n, len(data.lengths))
    draw_states = len(data.states) * n // len(data.lengths)  # about: a draw's demonstrations' states
    # column generation: minutes a draw
    slow = protocol == "exact" and draw_states * len(data.states) > DENSE_PAIRS
    todo = [d for d in range(draws) if d not in done]
    if workers is None:
        workers = available_cores() if slow else 1
    workers = max(1, min(workers, len(todo) or 1))
    if slow:
        print(f"scoring the reference row of {data.name} with the exact state Wasserstein ({len(todo)} of "
              f"{draws} draws of {n} demonstrations against all to go, {workers} at a time; minutes a draw, "
              "once per dataset: cached beside it, each draw as it finishes)",
              file=sys.stderr, flush=True)
    draw_idx = [np.sort(np.random.default_rng([seed, d]).choice(len(data.lengths), n, replace=False))
                for d in range(draws)]
    keep = cache and path.parent.is_dir()

    def finished(d: int, scores: dict[str, float]) -> None:
        done[d] = scores
        if keep and len(done) < draws:
            # with the draws another process computing the same row kept meanwhile
            done.update({i: v for i, v in _kept_draws(partial, key, draws).items() if i not in done})
            _write_cache(partial, {"key": key, "draws": {str(i): done[i] for i in sorted(done)}})

    if workers == 1:
        for d in todo:
            if d not in done:
                finished(d, _draw_score(data, draw_idx[d], protocol))
    elif todo:  # the same scores, in draw order, from worker processes of one thread each
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=worker_threads, initargs=(1,))
        try:
            futures = {pool.submit(_draw_score, data, draw_idx[d], protocol): d for d in todo}
            for future in as_completed(futures):
                finished(futures[future], future.result())
        except BaseException as stop:
            # a draw failed: the queued draws are not started, those running are waited for and kept; stopped
            # by the user (Ctrl-C reaches the workers too): the draws finished so far are kept
            for future in futures:
                future.cancel()
            if not isinstance(stop, KeyboardInterrupt):
                for future, d in futures.items():
                    if not future.cancelled() and d not in done and future.exception() is None:
                        finished(d, future.result())
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    scores = [done[d] for d in range(draws)]
    if keep:
        _write_cache(path, {"key": key, "scores": scores})
        partial.unlink(missing_ok=True)
    return scores


def _row_cache(data: KitchenData, n: int, draws: int, seed: int, protocol: str) -> tuple[dict, Path, Path]:
    """The reference row's cache key, its file beside the dataset and the file of the draws kept so far."""
    key = {"version": SCORES_VERSION, "fingerprint": data.fingerprint, "n": n, "draws": draws, "seed": seed}
    if protocol != "subsample":  # (the subsample protocol's caches predate the field)
        key["state_w"] = protocol
    path = data_dir() / data.name / ("reference_scores.json" if protocol == "subsample"
                                     else f"reference_scores_{protocol}.json")
    return key, path, path.with_name(f"{path.stem}.partial.json")


def scored_draws(data: KitchenData, protocol: str, n: int = SUBSAMPLE_DEMOS, draws: int = SUBSAMPLE_DRAWS,
                 seed: int = 0) -> dict[int, dict[str, float]]:
    """The reference row's draws cached so far (the whole row, or the draws a stopped computation kept),
    computing none: what ``subsample_scores`` would not have to score again."""
    whole, kept = _cached(*_row_cache(data, n, draws, seed, protocol), draws)
    return dict(enumerate(whole)) if whole is not None else kept


def _cached(key: dict, path: Path, partial: Path, draws: int
            ) -> tuple[list[dict[str, float]] | None, dict[int, dict[str, float]]]:
    """The whole row where its cache holds it (else None), and else the draws a stopped computation kept."""
    saved = _read_cache(path, key)
    if saved is not None and _draws_ok(saved.get("scores"), draws):
        return saved["scores"], {}
    return None, _kept_draws(partial, key, draws)


def _draws_ok(scores: object, draws: int) -> bool:
    """Whether a cache's scores are ``draws`` draws' (a copied or hand-edited file may not be)."""
    return isinstance(scores, list) and len(scores) == draws and all(isinstance(s, dict) for s in scores)


def _kept_draws(partial: Path, key: dict, draws: int) -> dict[int, dict[str, float]]:
    """The draws a stopped computation of ``key`` kept (none where the file is absent, damaged or another
    key's)."""
    kept = (_read_cache(partial, key) or {}).get("draws")
    if not isinstance(kept, dict):
        return {}
    return {int(d): v for d, v in kept.items()
            if isinstance(d, str) and d.isdecimal() and int(d) < draws and isinstance(v, dict)}


def _read_cache(path: Path, key: dict) -> dict | None:
    """A cache file's contents where it was written for ``key`` (None if absent, damaged or another key's:
    recomputed)."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return saved if isinstance(saved, dict) and saved.get("key") == key else None


def _write_cache(path: Path, content: dict) -> None:
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(content, indent=1))
    tmp.replace(path)


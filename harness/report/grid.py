"""Shared helpers over a suite's grid: runs grouped by cell, cells in the suite's order, labels,
and the note listing what some cells ran with beyond the budget and the method's defaults."""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from harness.config import stable_hash, to_dict
from harness.metrics import bootstrap_means, percentile_interval
from harness.registry import METHODS
from harness.report.context import Context
from harness.report.table import Cell
from harness.specs import Budget
from harness.tracking import RunRecord

#: a grid cell: method, architecture, sampler options as JSON (the run's tags)
Key = tuple[str, str, str]


def cells(runs: Sequence[RunRecord]) -> dict[Key, list[RunRecord]]:
    """Runs grouped by grid cell (method, architecture, sampler), seeds in order."""
    out: dict[Key, list[RunRecord]] = defaultdict(list)
    for r in sorted(runs, key=lambda r: int(r.tags.get("seed", 0))):
        out[(r.tags["method"], r.tags["arch"], r.tags.get("sampler", "{}"))].append(r)
    return out


def cell_order(ctx: Context, key: Key) -> tuple[int, int, str]:
    """Sort key of a cell: the suite's method order, then its architecture order, then sampler."""
    methods, archs = ctx.suite.methods(), ctx.suite.archs()
    m, a, s = key
    return (methods.index(m) if m in methods else 99, archs.index(a) if a in archs else 99, s)


def sampler_label(sampler: str) -> str:
    """``{"w": 4.0}`` -> ``w=4``."""
    opts = json.loads(sampler or "{}")
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in opts.items())


def method_label(key: Key) -> str:
    """The method's name with its sampler options: ``diffusion_x (M=8)``."""
    m, _, s = key
    extra = sampler_label(s)
    return f"{m} ({extra})" if extra else m


def find_cell(groups: dict[Key, list[RunRecord]], method: str, arch: str, **sampler: float) -> Key | None:
    """The cell of ``method`` on ``arch`` with exactly these sampler options, if it ran."""
    for key in groups:
        m, a, s = key
        if m == method and a == arch and json.loads(s or "{}") == sampler:
            return key
    return None


#: resamples of a cell's bootstrap interval
CELL_BOOTSTRAP = 2000


def cell_interval(per_run: Sequence[np.ndarray], per_rollout: bool, seed_text: str,
                  level: float = 0.95) -> tuple[float, float] | None:
    """The percentile bootstrap interval of a cell's mean, stratified over seeds and (``per_rollout``) each
    seed's rollouts (``harness.metrics.bootstrap_means``), seeded by ``seed_text``: the same runs give the
    same interval. None for fewer than 2 runs of a per-run metric."""
    if not per_run or (not per_rollout and len(per_run) < 2):
        return None
    rng = np.random.default_rng(int(stable_hash(seed_text), 16) % 2**32)
    return percentile_interval(bootstrap_means(per_run, rng, CELL_BOOTSTRAP, per_rollout), level)


def metric_cell(runs: Sequence[RunRecord], key: str, ctx: Context | None = None) -> Cell:
    """Mean ± SE of one metric over runs (a run without it counts as missing), with its bootstrap interval and
    the runs' ids. The interval is over seeds and rollouts where ``ctx`` is given and every run's rollouts
    hold the metric (``Env.per_rollout``), over seeds otherwise."""
    values = [r.metrics.get(key, float("nan")) for r in runs]
    ids = tuple(r.origin for r in runs)
    held = [r for r, v in zip(runs, values, strict=True) if not np.isnan(v)]  # a missing value is left out
    ci = cell_interval(*run_samples(held, key, ctx), f"{key}:{','.join(ids)}")
    return dataclasses.replace(Cell.of(values), ci=ci, runs=ids)


def run_samples(runs: Sequence[RunRecord], key: str, ctx: Context | None) -> tuple[list[np.ndarray], bool]:
    """What a bootstrap of one metric draws from ``runs`` (each holding it): every run's per-rollout scores
    where ``ctx`` is given and every run's rollouts hold the metric (``Env.per_rollout``), with True; else
    each run's one value, with False."""
    rollouts = [ctx.per_rollout(r).get(key) for r in runs] if ctx is not None and runs else [None]
    if all(x is not None and len(x) for x in rollouts):
        return [np.asarray(x, dtype=np.float64) for x in rollouts], True
    return [np.array([r.metrics[key]], dtype=np.float64) for r in runs], False


def departures(params: dict[str, str], budget: Budget, method: str) -> str:
    """``k=v`` for each field a run's recorded ``params`` set otherwise than ``budget`` and ``method``'s
    config defaults, sorted ("" for none)."""
    base = {f"budget.{k}": str(v) for k, v in to_dict(budget).items()}
    defaults = {f"method_config.{f.name}": str(f.default)
                for f in dataclasses.fields(METHODS.get(method).Config)}
    diff = {k: v for k, v in params.items()
            if (k in base and base[k] != v) or (k in defaults and defaults[k] != v)}
    return ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in sorted(diff.items()))


def overrides_note(ctx: Context, runs: Sequence[RunRecord]) -> list[str]:
    """What some cells ran with beyond the suite's budget and the method's defaults."""
    budget = ctx.suite.budget(ctx.budget)
    notes = []
    seen = set()
    for key, rs in sorted(cells(runs).items(), key=lambda kv: cell_order(ctx, kv[0])):
        # the suite's budget for the cell's architecture (Suite.arch_budgets) is no override
        arch_budget = dataclasses.replace(budget, **ctx.suite.arch_changes(ctx.budget, key[1]))
        text = departures(rs[0].params, arch_budget, key[0])
        if text and (key[0], text) not in seen:
            seen.add((key[0], text))
            notes.append(f"{key[0]} ran with {text}.")
    return notes

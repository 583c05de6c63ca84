"""``harness plan``: what a suite's grid will cost on this machine, measured before it runs.

For each grid cell (a method on an architecture with its sampler options; its seeds cost the same) the plan
times a few optimiser steps of the cell's model at its budget's batch, precision and architecture, and a few
evaluation rollouts of it, on one thread (a job's share of the cores in a grid), then scales them to the
budget: the steps its training plans (``harness.specs.planned_steps``) and, per seed, one evaluation at the
end and one per learning-curve point, each of the budget's ``n_eval`` rollouts. Two short runs of each
separate a fixed cost (normalisation, clustering; an evaluation's once-per-evaluation metrics) from the cost
per step and per rollout. The figures are estimates: a model's later steps cost what its first do, but an
evaluation's rollouts of a trained model may run longer or shorter than an untrained one's. What an env's
final evaluation computes beyond what a few rollouts show (the kitchen's exact state Wasserstein, a solve of
minutes) and what it computes once per dataset (its exact reference row) come from the env
(``Env.planned_scoring``).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from harness.api import ScoringCost
from harness.job import EVAL_SEED, BoundPolicy, budget_subset, build_model, env_and_data, train_key
from harness.registry import METHODS
from harness.specs import JobSpec, budget_of, planned_steps, steps_per_epoch

#: optimiser steps before the timed ones (and the size of the shorter of the two timed fits)
WARM = 3


@dataclass(frozen=True)
class CellCost:
    """One grid cell's measured costs and what its budget makes of them (core-seconds for all its seeds)."""

    method: str
    arch: str
    sampler: str
    seeds: int
    steps: int  # 0: a sampler variant of the row above, trained with it
    step_s: float
    setup_s: float
    evaluations: int  # per seed: the final one and one per learning-curve point
    n_eval: int
    rollout_s: float
    eval_fixed_s: float
    #: what each seed's final evaluation costs beyond its timed rollouts, and once per dataset (None: nothing)
    scoring: ScoringCost | None = None

    @property
    def train_s(self) -> float:
        return self.seeds * (self.setup_s + self.steps * self.step_s)

    @property
    def eval_s(self) -> float:
        final = self.scoring.final_s if self.scoring is not None else None
        return (self.seeds * self.evaluations * (self.eval_fixed_s + self.n_eval * self.rollout_s)
                + self.seeds * (final or 0.0))

    @property
    def total_s(self) -> float:
        return self.train_s + self.eval_s


def _timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _two_point(cost: Callable[[int], float], small: int, large: int) -> tuple[float, float]:
    """(fixed, per unit) from the costs of ``small`` and ``large`` units."""
    a, b = cost(small), cost(large)
    per = max(b - a, 0.0) / (large - small)
    return max(a - small * per, 0.0), per


def check_sizes(steps: int, rollouts: int) -> None:
    """What ``measure`` times must be at least one step and one rollout beyond the shorter run."""
    if steps < 1 or rollouts < 1:
        raise ValueError(f"--steps and --rollouts must be at least 1, not {steps} and {rollouts}")


def measure(jobs: Sequence[JobSpec], steps: int = 20, rollouts: int = 2, device: str = "cpu",
            report: Callable[[CellCost], None] | None = None) -> list[CellCost]:
    """Each cell of ``jobs`` timed (``steps`` optimiser steps beyond a few warm-up ones, ``rollouts``
    rollouts beyond one), in the grid's order; ``report`` is called with each as it is measured. A task's
    sampler variants share its training: the first carries its cost."""
    check_sizes(steps, rollouts)
    # a task's training key as seed 0's: a cell's seeds and sampler variants share its training; a variant is
    # its method's (Diffusion-X and Diffusion-KDE evaluate Diffusion BC's model at their own cost) and sampler
    tasks: dict[tuple, dict[tuple, list[JobSpec]]] = {}
    for job in jobs:
        training = train_key(dataclasses.replace(job, seed=0))
        tasks.setdefault(training, {}).setdefault((job.method, job.sampler), []).append(job)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        out = []
        for variants in tasks.values():
            for cost in _measure_task(list(variants.values()), steps, rollouts, device):
                out.append(cost)
                if report is not None:
                    report(cost)
        return out
    finally:
        torch.set_num_threads(threads)


def _measure_task(variants: list[list[JobSpec]], steps: int, rollouts: int, device: str) -> list[CellCost]:
    """One task's training timed once, then each sampler variant's evaluation."""
    job = variants[0][0]
    env, data, _ = env_and_data(job.env)
    budget = budget_of(job.budget_config)
    train = budget_subset(data, budget)
    planned = planned_steps(len(train), budget)
    trained = {}

    def fit(n: int) -> float:
        model = build_model(job, env, device)
        # n steps whatever the budget's own cap and epochs
        short = dataclasses.replace(budget, epochs=10**9, max_steps=n, eval_fractions=())
        with model.steps_as_in(planned):  # a long run's steps (a transformer's compiled head)
            t = time.perf_counter()
            out = model.fit(train, short)
            seconds = time.perf_counter() - t
        trained["model"], trained["out"] = model, out
        return seconds

    fit(WARM)  # the process's and the architecture's first steps (allocator, kernels) are not the cell's
    setup_s, step_s = _two_point(fit, WARM, WARM + steps)
    # a compiled head's compile lands in a fit's first step, a few seconds each time: the longer fit's steady
    # steps give its cost per step, and the shorter fit (setup_s + WARM * step_s) less its steps the rest
    steady = trained["out"].get("train/steady_seconds_per_epoch")
    if steady is not None and trained["out"].get("train/compiled"):
        steady_s = steady / steps_per_epoch(len(train), budget)
        setup_s, step_s = max(setup_s + WARM * (step_s - steady_s), 0.0), steady_s
    costs = []
    for i, group in enumerate(variants):
        first = group[0]
        policy = BoundPolicy(trained["model"].as_variant(METHODS.get(first.method)), dict(first.sampler))

        def evaluate(n: int, policy: BoundPolicy = policy, first: JobSpec = first) -> float:
            with tempfile.TemporaryDirectory(prefix="harness-plan-") as tmp:
                return _timed(lambda: env.evaluate(policy, n, EVAL_SEED, Path(tmp), first.options))

        if i == 0:
            evaluate(1)  # the env's first rollout (loading its model, starting its workers) is not the cell's
        eval_fixed_s, rollout_s = _two_point(evaluate, 1, 1 + rollouts)
        seeds = len({j.seed for j in group})
        costs.append(CellCost(first.method, first.arch,
                              ", ".join(f"{k}={v}" for k, v in first.sampler) or "default", seeds,
                              planned if i == 0 else 0, step_s if i == 0 else 0.0, setup_s if i == 0 else 0.0,
                              1 + len(first.budget_config.get("eval_fractions", ())),
                              first.budget_config["n_eval"], rollout_s, eval_fixed_s,
                              env.planned_scoring(first.budget_config["n_eval"])))
    return costs


def table(costs: Sequence[CellCost], workers: int) -> str:
    """The plan as Markdown: a row per cell, then the totals and the wall time on ``workers`` cores."""
    head = ("| method | arch | sampler | seeds | steps | ms per step | training core-h | evaluations | "
            "s per rollout | evaluation core-h | core-h |")
    lines = [head, "|---|---|---|--:|--:|--:|--:|--:|--:|--:|--:|"]
    for c in costs:
        trained = (f"{c.steps} | {c.step_s * 1e3:.1f} | {c.train_s / 3600:.2f}" if c.steps else
                   "(trained above) | | 0")
        lines.append(f"| {c.method} | {c.arch} | {c.sampler} | {c.seeds} | {trained} | "
                     f"{c.seeds * c.evaluations} x {c.n_eval} | {c.rollout_s:.3g} | "
                     f"{c.eval_s / 3600:.2f} | {c.total_s / 3600:.2f} |")
    scorings = list({c.scoring.once: c.scoring for c in costs if c.scoring is not None}.values())
    once_s = 0.0
    for sc in scorings:  # what an env computes once per dataset: one row each, counted once
        if sc.once_s is not None:
            once_s += sc.once_s
            lines.append(f"| {sc.once} | | | | | | 0 | | | {sc.once_s / 3600:.2f} | {sc.once_s / 3600:.2f} |")
    total = (sum(c.total_s for c in costs) + once_s) / 3600
    train = sum(c.train_s for c in costs) / 3600
    lines.append(f"| **total** | | | {sum(c.seeds for c in costs)} | | | {train:.2f} | | | "
                 f"{total - train:.2f} | **{total:.2f}** |")
    cores = f"{workers} core{'s' if workers != 1 else ''}"
    lines += ["", f"About {total / max(workers, 1):.1f} hours of wall time on {cores} (one job a core)."]
    for sc in scorings:
        if sc.final_s is None:
            lines += ["", f"Not in the totals: {sc.what} of each final evaluation, and {sc.once}; {sc.how}."]
        else:
            left = "done." if sc.once_s == 0 else f"{sc.once_s / 3600:.2f} core-hours still to go."
            lines += ["", (f"In the evaluation core-hours: {sc.what} of each final evaluation, about "
                           f"{sc.final_s:,.0f} s beyond its timed rollouts ({sc.how}); and {sc.once}, "
                           f"{left}")]
    return "\n".join(lines)

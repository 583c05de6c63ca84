"""What a report table or figure gets and gives back: the context of one suite's runs under one
budget, and the items it writes (files, with the runs behind them)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from harness.registry import ENVS
from harness.report.carried import Facts
from harness.report.table import Table
from harness.report.writers import latex, markdown
from harness.specs import Suite
from harness.tracking import RunRecord, Tracker

V = TypeVar("V")


@dataclass
class Context:
    """One suite's finished runs under one budget, and where its tables and figures go."""

    suite: Suite
    budget: str
    runs: list[RunRecord]
    tracker: Tracker
    out_dir: Path
    scratch: Path
    #: work done once per ``harness report`` and shared by every table of it (a loaded dataset,
    #: reference scores): keyed by what the value depends on
    memo: dict[Any, Any] = field(default_factory=dict)
    #: manifest fields on which this context's runs differ, allowed by ``--allow-mixed`` (said under each
    #: table)
    mixed: list[str] = field(default_factory=list)
    #: the dataset facts of the export the runs were read from, by key (``harness.report.carried``; empty for
    #: a store): what a table reads from a dataset that is not on this machine
    carried: Mapping[str, Facts] = field(default_factory=dict)
    #: lines for the top of the index page (every report of this ``harness report`` adds to the same list)
    notices: list[str] = field(default_factory=list)

    def artifact(self, run: RunRecord, path: str) -> Path:
        """A run's artifact, downloaded once into the report's scratch directory."""
        local = self.scratch / run.run_id / path
        if local.exists():
            return local
        return self.tracker.download(run.run_id, path, self.scratch / run.run_id)

    def has_artifact(self, run: RunRecord, path: str) -> bool:
        """Whether a run holds an artifact (runs imported from an export lack their checkpoints)."""
        return (self.scratch / run.run_id / path).exists() or self.tracker.has_artifact(run.run_id, path)

    def per_rollout(self, run: RunRecord) -> dict[str, np.ndarray]:
        """A run's metrics per rollout, from its artifacts (``Env.per_rollout``; empty where the env keeps
        none or the run lacks them), read once per report."""
        def artifact(name: str) -> Path | None:
            return self.artifact(run, name) if self.has_artifact(run, name) else None

        def read() -> dict[str, np.ndarray]:
            env = self.once(("env", self.suite.env), lambda: ENVS.get(self.suite.env)())
            return env.per_rollout(artifact)

        return self.once(("per_rollout", run.run_id), read)

    def notice(self, line: str) -> None:
        """Say ``line`` at the top of the index page, once, naming this context's suite and budget."""
        line = f"suite `{self.suite.name}`, budget `{self.budget}`: {line}"
        if line not in self.notices:
            self.notices.append(line)

    def once(self, key: Any, compute: Callable[[], V]) -> V:
        """``compute()`` the first time ``key`` is asked for in this report, the memo after."""
        if key not in self.memo:
            self.memo[key] = compute()
        return self.memo[key]


@dataclass
class Item:
    """One table or figure on the index page, with what stands behind it."""

    title: str
    files: list[Path]
    suite: str
    budget: str
    datasets: list[str]
    run_ids: list[str] = field(default_factory=list)
    #: the table itself, for the HTML page (None: a figure)
    table: Table | None = None


#: a report: the tables and figures it writes for a context (registered in ``harness.registry.REPORTS``)
Report = Callable[[Context], list[Item]]


def datasets_of(runs: list[RunRecord]) -> list[str]:
    return sorted({f"{r.tags.get('dataset', '?')} ({r.tags.get('dataset_fingerprint', '?')})" for r in runs})


def write_table(ctx: Context, table: Table, runs: list[RunRecord]) -> Item:
    """Write ``table`` as Markdown and LaTeX, with the budget, datasets and run count under it."""
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    table.notes = [*table.notes, f"Budget: {ctx.budget}.", f"Dataset: {'; '.join(datasets_of(runs))}.",
                   f"Runs: {len(runs)} (mean ± standard error over training seeds).",
                   *(f"Mixed evaluations (--allow-mixed): {m}." for m in ctx.mixed)]
    md, tex = ctx.out_dir / f"{table.name}.md", ctx.out_dir / f"{table.name}.tex"
    md.write_text(markdown(table))
    tex.write_text(latex(table))
    return Item(table.title, [md, tex], ctx.suite.name, ctx.budget, datasets_of(runs),
                [r.origin for r in runs], table)


def figure_item(ctx: Context, title: str, files: list[Path], runs: list[RunRecord]) -> Item:
    """The index entry of a figure drawn from ``runs``."""
    return Item(title, files, ctx.suite.name, ctx.budget, datasets_of(runs), [r.origin for r in runs])

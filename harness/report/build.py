"""``harness report``: export tracked runs to ``results/runs.csv``, render every suite's tables
and figures per budget, and write ``reports/index.md``."""

from __future__ import annotations

import csv
import shutil
import tempfile
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from harness.registry import SUITES
from harness.report.table import Table
from harness.report.writers import latex, markdown
from harness.specs import Suite
from harness.tracking import RunRecord, Tracker


@dataclass
class Context:
    """What a report builder gets: one suite's finished runs under one budget."""

    suite: Suite
    budget: str
    runs: list[RunRecord]
    tracker: Tracker
    out_dir: Path
    scratch: Path

    def artifact(self, run: RunRecord, path: str) -> Path:
        return self.tracker.download(run.run_id, path, self.scratch / run.run_id)


@dataclass
class Item:
    """One table or figure on the index page, with what stands behind it."""

    title: str
    files: list[Path]
    suite: str
    budget: str
    datasets: list[str]
    run_ids: list[str] = field(default_factory=list)


Builder = Callable[[Context], list[Item]]
BUILDERS: dict[str, Builder] = {}


def builder(name: str) -> Callable[[Builder], Builder]:
    def deco(fn: Builder) -> Builder:
        if name in BUILDERS:
            raise ValueError(f"duplicate report builder {name!r}")
        BUILDERS[name] = fn
        return fn

    return deco


def datasets_of(runs: list[RunRecord]) -> list[str]:
    return sorted({f"{r.tags.get('dataset', '?')} ({r.tags.get('dataset_fingerprint', '?')})" for r in runs})


def write_table(ctx: Context, table: Table, runs: list[RunRecord]) -> Item:
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    table.notes = [*table.notes, f"Budget: {ctx.budget}.", f"Dataset: {'; '.join(datasets_of(runs))}.",
                   f"Runs: {len(runs)} (mean ± standard error over training seeds)."]
    md, tex = ctx.out_dir / f"{table.name}.md", ctx.out_dir / f"{table.name}.tex"
    md.write_text(markdown(table))
    tex.write_text(latex(table))
    return Item(table.title, [md, tex], ctx.suite.name, ctx.budget, datasets_of(runs), [r.run_id for r in runs])


def export_runs(runs: list[RunRecord], path: Path) -> Path:
    """The tidy per-run table: one row per run, params/metrics/tags as prefixed columns."""
    rows = []
    for r in runs:
        row = {"run_id": r.run_id, "experiment": r.experiment, "status": r.status}
        row.update({f"tag.{k}": v for k, v in r.tags.items() if not k.startswith("mlflow.")})
        row.update({f"param.{k}": v for k, v in r.params.items()})
        row.update({f"metric.{k}": v for k, v in r.metrics.items()})
        rows.append(row)
    keys = sorted({k for row in rows for k in row}, key=lambda k: (k.split(".")[0] != "run_id", k))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    return path


def build_reports(tracker: Tracker, out: Path, suite: str | None = None, results: Path = Path("results")) -> Path:
    from harness.report import claw, gridworld, kitchen  # noqa: F401  (registers their builders)

    runs = tracker.runs(suite)
    export_runs(runs, results / "runs.csv")
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        groups[(r.tags.get("suite", r.experiment), r.tags.get("budget", "?"))].append(r)
    items: list[Item] = []
    scratch = Path(tempfile.mkdtemp(prefix="harness-report-"))
    try:
        for (suite_name, budget), group in sorted(groups.items()):
            s = SUITES.get(suite_name)
            ctx = Context(s, budget, group, tracker, out / suite_name / budget, scratch)
            for feed in s.feeds:
                items.extend(BUILDERS[feed](ctx))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return write_index(out, items, tracker.uri, len(runs))


def write_index(out: Path, items: list[Item], uri: str, n_runs: int) -> Path:
    lines = ["# Reports", "", (f"Built from {n_runs} finished runs in `{uri}` "
             "(exported to `results/runs.csv`). Every number below comes from the runs listed with it."), ""]
    if not items:
        lines.append("No finished runs yet: run `harness run --suite claw` first.")
    for it in items:
        files = ", ".join(f"[{p.suffix[1:]}]({p.relative_to(out).as_posix()})" for p in it.files)
        lines += [f"## {it.title}", "", f"- suite `{it.suite}`, budget `{it.budget}`, {len(it.run_ids)} runs",
                  f"- dataset: {'; '.join(it.datasets)}", f"- files: {files}"]
        if it.files[0].suffix == ".png":
            lines += ["", f"![{it.title}]({it.files[0].relative_to(out).as_posix()})"]
        lines += ["", "<details><summary>MLflow run ids</summary>", "", " ".join(it.run_ids), "", "</details>", ""]
    index = out / "index.md"
    index.write_text("\n".join(lines) + "\n")
    return index

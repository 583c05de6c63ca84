"""``harness report``: export tracked runs to ``reports/runs.csv`` (and ``results/``), render every suite's
tables and figures per budget, and write ``reports/index.md``.

A suite's tables are the reports it ``feeds`` (``harness.registry.REPORTS``); the core knows
none of them by name. Runs of a suite that is no longer registered are skipped with a warning.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from harness.registry import REPORTS, SUITES, RegistryError
from harness.report import carried
from harness.report.claims import claims_report
from harness.report.context import Context, Item
from harness.report.html import write_html
from harness.report.manifest import mixed_fields
from harness.rescore import one_protocol, rescorable_of
from harness.tracking import IMPORTED_FROM, RunRecord, Tracker


def export_runs(tracker: Tracker, path: Path, suite: str | None = None,
                runs: Sequence[RunRecord] | None = None, scratch_store: bool = False) -> Path:
    """The tidy per-run table of the FINISHED runs (of one suite, or all; each job's latest: ``runs``, read
    from ``tracker`` where not given), from ``mlflow.search_runs`` as a pandas frame: ``path`` (CSV) and its
    Parquet twin; each run's row has its MLflow columns (``run_id``, ``start_time``, ``metrics.*``,
    ``params.*``, ``tags.*``), ``experiment`` (its suite) and ``origin`` (the id the reports name it by: its
    export's id where it was imported, ``RunRecord.origin``). Both files are written under temporary names and
    moved into place.

    ``scratch_store``: ``tracker`` is a temporary store the runs were read into (``harness report --from``):
    its run ids and artifact paths are new each time and name nothing that stays, so ``run_id`` is the
    export's id (``origin``) and ``artifact_uri`` is left empty; the same export gives the same table on any
    machine."""
    import mlflow
    import pandas as pd

    exps = [e for e in tracker.client.search_experiments() if suite is None or e.name == suite]
    frame = pd.DataFrame()
    if exps:
        # search_runs reads the global tracking URI, which MLflow mirrors in $MLFLOW_TRACKING_URI: set it for
        # the call and put back exactly what was there (None unsets both), or a later Tracker() in this
        # process would open MLflow's default store instead of the harness's
        before = os.environ.get("MLFLOW_TRACKING_URI")
        mlflow.set_tracking_uri(tracker.uri)
        try:
            frame = mlflow.search_runs(experiment_ids=[e.experiment_id for e in exps], output_format="pandas",
                                       filter_string="attributes.status = 'FINISHED'")
        finally:
            mlflow.set_tracking_uri(before)
    if len(frame):  # superseded runs left out
        frame = frame[frame["run_id"].isin({r.run_id
                                            for r in (tracker.runs(suite) if runs is None else runs)})]
    if len(frame):
        names = {e.experiment_id: e.name for e in exps}
        frame.insert(1, "experiment", frame["experiment_id"].map(names))
        imported = frame.get(f"tags.{IMPORTED_FROM}", pd.Series(None, index=frame.index, dtype=object))
        frame.insert(2, "origin", imported.fillna(frame["run_id"]))  # RunRecord.origin: the id the pages name
        if scratch_store:
            frame["run_id"] = frame["origin"]
            frame["artifact_uri"] = None
        frame = frame.sort_values(["experiment", "origin"]).reset_index(drop=True)
        # MLflow lists the metric, param and tag columns in no fixed order: sorted, after the run's own
        # columns
        lead = [c for c in frame.columns if not c.startswith(("metrics.", "params.", "tags."))]
        frame = frame[lead + sorted(c for c in frame.columns if c not in lead)]
    else:
        frame = pd.DataFrame(columns=["run_id", "experiment", "origin", "status"])
    path.parent.mkdir(parents=True, exist_ok=True)
    for target, write in ((path, lambda f, p: f.to_csv(p, index=False)),
                          (path.with_suffix(".parquet"), lambda f, p: f.to_parquet(p, index=False))):
        tmp = target.with_name(f".{target.name}.tmp")
        write(frame, tmp)
        tmp.replace(target)
    return path


def _warn(msg: str) -> None:
    print(f"harness: warning: {msg}", file=sys.stderr)


def build_reports(tracker: Tracker, out: Path, suite: str | None = None,
                  results: Path | None = Path("results"), warn: Callable[[str], None] = _warn,
                  source: str | None = None, allow_mixed: Sequence[str] = (),
                  export: Path | None = None) -> Path:
    """``source`` names where the runs come from on the index page (default: the tracking URI). A suite's
    runs under one budget whose evaluation manifests differ (``harness.report.manifest``) get no tables,
    with a warning and a line on the index naming the field, unless ``allow_mixed`` names it. The runs table
    (``runs.csv`` and its Parquet twin) is written beside the page, which links it, and to ``results`` unless
    that is None (a report built from an export leaves the results folder's own table alone).

    ``export``: the export folder whose runs ``tracker`` (a temporary store) holds: the tables read the
    dataset facts it carries (``harness.report.carried``) where a dataset is not on this machine, and the runs
    table names the runs by the export's ids (``export_runs``)."""
    # in a fixed order (a store lists runs of equal start time in any order): the same runs, the same report
    runs = sorted(tracker.runs(suite), key=lambda r: (r.experiment, r.tags.get("job_id", ""), r.origin))
    carried_facts = carried.read(export) if export is not None else {}
    export_runs(tracker, out / "runs.csv", suite, runs, scratch_store=export is not None)
    if results is not None:
        results.mkdir(parents=True, exist_ok=True)
        for name in ("runs.csv", "runs.parquet"):
            shutil.copyfile(out / name, results / name)
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        groups[(r.tags.get("suite", r.experiment), r.tags.get("budget", "?"))].append(r)
    items: list[Item] = []
    refused: list[str] = []
    notices: list[str] = []
    memo: dict[Any, Any] = {}
    scratch = Path(tempfile.mkdtemp(prefix="harness-report-"))
    try:
        for (suite_name, budget), group in sorted(groups.items()):
            try:
                s = SUITES.get(suite_name)
            except RegistryError as e:
                warn(f"{len(group)} runs of suite {suite_name!r} (budget {budget}) skipped: {e.args[0]}")
                continue
            group = one_protocol(group, rescorable_of(s.env))  # a partly rescored table shows one protocol
            mixed = mixed_fields(group)
            blocked = [m for m in mixed if m.field not in allow_mixed]
            if blocked:
                why = "; ".join(m.describe() for m in blocked)
                refused.append(f"suite `{suite_name}`, budget `{budget}`: no tables, its {len(group)} runs "
                               f"are not comparable ({why}); `--allow-mixed {blocked[0].field}` puts them "
                               "side by side")
                warn(refused[-1].replace("`", ""))
                continue
            ctx = Context(s, budget, group, tracker, out / suite_name / budget, scratch, memo,
                          [m.describe() for m in mixed], carried_facts, notices)
            for feed in s.feeds:
                items.extend(REPORTS.get(feed)(ctx))
            items.extend(claims_report(ctx))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    where = source or f"`{tracker.uri}`"
    write_html(out, items, where, len(runs), refused, runs, notices)
    return write_index(out, items, where, len(runs), refused, notices)


def write_index(out: Path, items: list[Item], source: str, n_runs: int, refused: Sequence[str] = (),
                notices: Sequence[str] = ()) -> Path:
    lines = ["# Reports", "", (f"Built from {n_runs} finished runs in {source} "
             "(exported to [runs.csv](runs.csv)). Every number below comes from the runs listed with it."),
             ""]
    lines += [f"- Refused: {r}." for r in refused] + ([""] if refused else [])
    lines += [f"- {n}" for n in notices] + ([""] if notices else [])
    if not items:
        lines.append("No finished runs yet: run a suite first (`harness list suites`, `harness run "
                     "--suite NAME`).")
    for it in items:
        files = ", ".join(f"[{p.suffix[1:]}]({p.relative_to(out).as_posix()})" for p in it.files)
        lines += [f"## {it.title}", "", f"- suite `{it.suite}`, budget `{it.budget}`, {len(it.run_ids)} runs",
                  f"- dataset: {'; '.join(it.datasets)}", f"- files: {files}"]
        if it.files[0].suffix == ".png":
            lines += ["", f"![{it.title}]({it.files[0].relative_to(out).as_posix()})"]
        lines += ["", "<details><summary>MLflow run ids</summary>", "", " ".join(it.run_ids), "",
                  "</details>", ""]
    index = out / "index.md"
    out.mkdir(parents=True, exist_ok=True)
    index.write_text("\n".join(lines) + "\n")
    return index


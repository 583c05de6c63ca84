"""Carry finished runs between tracking stores: ``harness export`` and ``harness import``.

An export is a plain folder that can be committed (``results/reference/``) or copied to another
machine: ``runs.jsonl`` (one run a line: its id, experiment, status, start and end times, params,
tags, every metric with its full history, and which artifacts came along) and
``artifacts/<run id>/`` (the run's artifacts up to a size limit; checkpoints and raw rollouts are
left out and listed as such). ``manifest.json`` says what was exported, from where and when.

Importing recreates each run in a store (with its original times, steps and tags, and a tag
``imported_from`` naming the original run id), so ``harness report`` reads it as any run and
``harness run`` counts its job as done: a grid too long for one sitting continues in another
store. A job that already has a FINISHED run in the target store is skipped, so importing twice
adds nothing.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from harness.tracking import IMPORTED_FROM, Tracker

FORMAT = 1
RUNS_FILE = "runs.jsonl"
MANIFEST = "manifest.json"
#: default size limit of an exported artifact: keeps summaries and per-rollout logs, leaves out
#: checkpoints and raw rollout states (megabytes per run)
MAX_ARTIFACT_BYTES = 512 * 1024


class TransferError(ValueError):
    """A folder that is no export, or an export this version cannot read."""


@dataclass(frozen=True)
class ExportSummary:
    runs: int
    artifacts: int
    left_out: int
    path: Path


@dataclass(frozen=True)
class ImportSummary:
    imported: int
    skipped: int


def export_runs(tracker: Tracker, dest: Path, suite: str | None = None, budget: str | None = None,
                max_artifact_bytes: int = MAX_ARTIFACT_BYTES) -> ExportSummary:
    """Write the FINISHED runs of ``tracker`` (of one suite, one budget, or all) to ``dest``: each job's latest
    (``Tracker.runs``), as the reports read them.

    The folder is written beside ``dest`` and moved into place at the end, so an interrupted export
    leaves the previous one untouched."""
    runs = [r for r in tracker.runs(suite) if budget is None or r.tags.get("budget") == budget]
    dest = Path(dest)
    tmp = dest.with_name(dest.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        n = _write_export(tracker, runs, tmp, suite, budget, max_artifact_bytes)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # nothing half-written stays behind
        raise
    shutil.rmtree(dest, ignore_errors=True)
    tmp.replace(dest)
    return ExportSummary(*n, dest)


def _write_export(tracker: Tracker, runs: list, tmp: Path, suite: str | None, budget: str | None,
                  max_artifact_bytes: int) -> tuple[int, int, int]:
    (tmp / "artifacts").mkdir(parents=True)
    n_files = n_left = 0
    client = tracker.client
    lines = []
    for r in sorted(runs, key=lambda r: (r.experiment, r.tags.get("job_id", ""), r.run_id)):
        info = client.get_run(r.run_id)
        history = {key: [[m.step, m.value, m.timestamp] for m in client.get_metric_history(r.run_id, key)]
                   for key in sorted(info.data.metrics)}
        kept, left = _copy_artifacts(tracker, r.run_id, tmp / "artifacts" / r.run_id, max_artifact_bytes)
        n_files, n_left = n_files + len(kept), n_left + len(left)
        tags = {k: v for k, v in info.data.tags.items() if not k.startswith("mlflow.") or k == "mlflow.runName"}
        lines.append(json.dumps({
            "run_id": r.run_id, "experiment": r.experiment, "status": info.info.status,
            "start_time": info.info.start_time, "end_time": info.info.end_time,
            "params": dict(sorted(info.data.params.items())), "tags": dict(sorted(tags.items())),
            "metrics": history, "artifacts": kept, "left_out": left}, sort_keys=True))
    (tmp / RUNS_FILE).write_text("".join(line + "\n" for line in lines))
    (tmp / MANIFEST).write_text(json.dumps({
        "format": FORMAT, "exported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "runs": len(lines), "suite": suite or "all", "budget": budget or "all",
        "max_artifact_bytes": max_artifact_bytes, "artifacts": n_files, "left_out": n_left}, indent=1) + "\n")
    return len(lines), n_files, n_left


def _copy_artifacts(tracker: Tracker, run_id: str, dest: Path, limit: int) -> tuple[list[str], list[list[Any]]]:
    """Download a run's artifacts no larger than ``limit`` bytes; (kept paths, [path, size] left out)."""
    kept: list[str] = []
    left: list[list[Any]] = []
    stack = [""]
    while stack:
        for f in tracker.client.list_artifacts(run_id, stack.pop() or None):
            if f.is_dir:
                stack.append(f.path)
            elif (f.file_size or 0) > limit:
                left.append([f.path, int(f.file_size or 0)])
            else:
                dest.mkdir(parents=True, exist_ok=True)
                target = dest / Path(f.path).parent
                target.mkdir(parents=True, exist_ok=True)
                tracker.client.download_artifacts(run_id, f.path, str(target))
                kept.append(f.path)
    return sorted(kept), sorted(left)


def read_export(src: Path) -> list[dict[str, Any]]:
    """The runs of an export folder, checked."""
    src = Path(src)
    manifest, runs_file = src / MANIFEST, src / RUNS_FILE
    if not src.is_dir():
        raise TransferError(f"{src}: no such export folder (make one with `harness export --to {src}`)")
    if not manifest.is_file() or not runs_file.is_file():
        raise TransferError(f"{src}: not a run export: it needs {MANIFEST} and {RUNS_FILE}")
    try:
        fmt = json.loads(manifest.read_text()).get("format")
    except json.JSONDecodeError as e:
        raise TransferError(f"{manifest}: not JSON ({e.msg}, line {e.lineno})") from None
    if fmt != FORMAT:
        raise TransferError(f"{manifest}: export format {fmt!r}; this harness reads format {FORMAT}")
    runs = []
    for i, line in enumerate(runs_file.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            run = json.loads(line)
        except json.JSONDecodeError as e:
            raise TransferError(f"{runs_file}, line {i}: not JSON ({e.msg})") from None
        missing = [k for k in ("run_id", "experiment", "status", "params", "tags", "metrics") if k not in run]
        if missing:
            raise TransferError(f"{runs_file}, line {i}: missing field(s) {', '.join(missing)}")
        runs.append(run)
    return runs


def import_runs(tracker: Tracker, src: Path) -> ImportSummary:
    """Recreate the runs of the export ``src`` in ``tracker``'s store; a job already FINISHED there
    (or a run imported before) is skipped."""
    runs = read_export(src)
    done: dict[str, set[str]] = {}
    imported = skipped = 0
    for run in runs:
        suite = run["experiment"]
        if suite not in done:
            done[suite] = tracker.finished_job_ids(suite) | {
                r.tags.get(IMPORTED_FROM, "") for r in tracker.runs(suite, status=None, superseded=True)}
        job_id = run["tags"].get("job_id", "")
        if run["run_id"] in done[suite] or (run["status"] == "FINISHED" and job_id in done[suite]):
            skipped += 1
            continue
        art = Path(src) / "artifacts" / run["run_id"]
        tracker.log_run(suite, tags={**run["tags"], IMPORTED_FROM: run["run_id"]}, params=run["params"],
                        metrics=run["metrics"], status=run["status"], start_time=run.get("start_time"),
                        end_time=run.get("end_time"), artifact_dir=art if art.is_dir() else None)
        done[suite] |= {run["run_id"], job_id}
        imported += 1
    return ImportSummary(imported, skipped)

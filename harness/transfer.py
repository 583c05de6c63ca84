"""Carry finished runs between tracking stores: ``harness export`` and ``harness import``.

An export is a plain folder that can be committed (``results/reference/``) or copied to another
machine: ``runs.jsonl`` (one run a line: its id, experiment, status, start and end times, params,
tags, every metric with its full history, and which artifacts came along) and
``artifacts/<run id>/`` (the run's artifacts up to a size limit; checkpoints and raw rollouts are
left out and listed as such), and ``datasets/<name>-<fingerprint>/`` (what the tables read from the runs'
demonstrations, computed where they are on this machine: ``harness.report.carried``, so a report built from
the export needs none). ``manifest.json`` says what was exported, from where and when, where each dataset's
facts came from, and which runs are labelled (trained on data whose bytes depend on the CPU).

Importing recreates each run in a store (with its original times, steps and tags, and a tag
``imported_from`` naming the original run id), so ``harness report`` reads it as any run and
``harness run`` counts its job as done: a grid too long for one sitting continues in another
store. A job that already has a FINISHED run in the target store is skipped, so importing twice
adds nothing.

An export made with the grid's resume files (``resume_from``, ``harness export --resume``) also carries, in
``resume/<job id>.pt``, the resume file of each of its suite's trainings that stopped part way; importing puts
each one into the staging root's ``_resume/`` (unless a file there is as far on), so a training longer than a
sitting goes on in the next one from where the last stopped, even on another machine.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from harness.resume import RESUME_DIR, saved_step
from harness.specs import parse_job_id
from harness.tracking import IMPORTED_FROM, RunRecord, Tracker

FORMAT = 1
RUNS_FILE = "runs.jsonl"
MANIFEST = "manifest.json"
#: an export's folder of carried resume files (trainings stopped part way)
RESUME = "resume"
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
    #: resume files carried (trainings stopped part way)
    resumes: int = 0


@dataclass(frozen=True)
class ImportSummary:
    imported: int
    skipped: int
    #: carried resume files put into the staging root, and those left out (one there as far on)
    resumed: int = 0
    resume_kept: int = 0


def check_destination(dest: Path) -> None:
    """Refuse, before anything is read or written, a folder an export cannot go to: one that names no folder,
    lies under a file, or is something other than a new folder, an empty one or an earlier export (an export
    replaces its folder whole)."""
    dest = Path(dest)
    if dest.name in ("", ".", ".."):
        raise TransferError(f"cannot export to {dest}: it names no folder of its own (an export replaces its "
                            "folder whole); give a new one, e.g. results/reference")
    if dest.exists() or dest.is_symlink():
        if not dest.is_dir() or dest.is_symlink():
            raise TransferError(f"cannot export to {dest}: it is a file or a link, not a folder")
        if any(dest.iterdir()) and not ((dest / MANIFEST).is_file() and (dest / RUNS_FILE).is_file()):
            raise TransferError(f"cannot export to {dest}: it is a folder that holds no export (no "
                                f"{MANIFEST} and {RUNS_FILE}), and an export replaces its folder whole; give "
                                "a new or empty one")
    for parent in dest.parents:  # as given: the message names what the user typed
        if parent.exists():
            if not parent.is_dir():
                raise TransferError(f"cannot export to {dest}: {parent} is a file, not a folder")
            break
    tmp = _partial(dest)
    if not tmp.exists():  # what only the system knows (no such place, no permission): try, and take it back
        made = _missing_parents(dest)
        try:
            tmp.mkdir(parents=True)
        except OSError as e:
            raise TransferError(f"cannot export to {dest}: {e.strerror or e} ({e.filename or tmp})") from None
        else:
            tmp.rmdir()
        finally:
            _remove_dirs(made)


def _partial(dest: Path) -> Path:
    """Where an export is written before it is moved to ``dest``."""
    return dest.with_name(dest.name + ".partial")


def _missing_parents(dest: Path) -> list[Path]:
    """The folders above ``dest`` that do not exist yet, outermost first."""
    return [p for p in reversed(dest.absolute().parents) if not p.exists()]


def _remove_dirs(made: list[Path]) -> None:
    """Remove the (empty) folders ``made``, innermost first."""
    for p in reversed(made):
        try:
            p.rmdir()
        except OSError:
            pass


def export_runs(tracker: Tracker, dest: Path, suite: str | None = None, budget: str | None = None,
                max_artifact_bytes: int = MAX_ARTIFACT_BYTES, update: bool = False,
                resume_from: Path | None = None) -> ExportSummary:
    """Write the FINISHED runs of ``tracker`` (of one suite, one budget, or all) to ``dest``: each job's
    latest (``Tracker.runs``), as the reports read them.

    With ``update``, ``dest`` is an earlier export and only its runs of ``suite`` (and ``budget``) are
    replaced by the store's: every other run keeps its line, its artifacts and its dataset's facts as they
    were, so a table retrained in one store joins an export made from others.

    The folder is written beside ``dest`` and moved into place at the end, so an interrupted export
    leaves the previous one untouched; a folder that cannot be written (``check_destination``, or what the
    system refuses: no such place, no permission) is a TransferError naming it, with nothing left behind.
    Replacing an earlier export, the facts it carried for a dataset the runs still use that is not on this
    machine (``harness.report.carried``) go into the new one as they were, source and all.

    With ``resume_from`` (a grid's staging root), the resume files there of ``suite``'s (and ``budget``'s)
    trainings go along in ``resume/``; an update keeps the earlier export's other resume files."""
    from harness.report import carried

    dest = Path(dest)
    check_destination(dest)
    kept = _kept(dest, suite, budget) if update else None
    runs = [r for r in tracker.runs(suite) if budget is None or r.tags.get("budget") == budget]
    resumes = _resume_files(Path(resume_from), suite, budget) if resume_from is not None else []
    if update and not runs and not resumes:  # it would only take the suite's runs out of the export
        raise TransferError(f"the store has no finished runs of suite {suite}"
                            + (f", budget {budget}" if budget else "") + f": {dest} is left as it is")
    previous = carried.read(dest) if (dest / MANIFEST).is_file() else {}  # an earlier export's dataset facts
    tmp = _partial(dest)
    old = dest.with_name(dest.name + ".replaced")
    made = _missing_parents(dest)  # the folders this export creates (removed again if it fails)
    try:
        try:
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.mkdir()
        except OSError as e:
            raise TransferError(f"cannot export to {dest}: {e.strerror or e} ({e.filename or tmp})") from None
        n = _write_export(tracker, runs, tmp, suite, budget, max_artifact_bytes, previous, kept, dest)
        n_resumes = _carry_resumes(resumes, tmp, dest if update else None, suite, budget)
        try:  # the previous export goes only once the new one is in place
            shutil.rmtree(old, ignore_errors=True)
            if dest.exists():
                dest.replace(old)
            tmp.replace(dest)
        except OSError as e:
            if old.exists() and not dest.exists():
                old.replace(dest)
            raise TransferError(f"cannot export to {dest}: {e.strerror or e}") from None
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # nothing half-written stays behind
        _remove_dirs(made)  # nor the folders made for it
        raise
    return ExportSummary(*n, dest, n_resumes)


def _matches(job_id: str, suite: str | None, budget: str | None) -> bool:
    """Whether ``job_id`` is a job of ``suite`` (and ``budget``); a name that is no job id is not."""
    try:
        key = parse_job_id(job_id)
    except ValueError:
        return False
    return (not suite or key.suite == suite) and (not budget or key.budget == budget)


def _resume_files(staging_root: Path, suite: str | None, budget: str | None) -> list[Path]:
    """What a stopped task of ``suite`` (and ``budget``) left under ``staging_root`` to go on from: the
    resume file of its training, and the sealed folder (model, record, artifacts) of each job it evaluated
    before it stopped (its task logs all its jobs together, once the last is evaluated)."""
    if not staging_root.is_dir():
        return []
    files = sorted(f for f in (staging_root / RESUME_DIR).glob("*.pt") if _matches(f.stem, suite, budget))
    return files + sorted(d for d in staging_root.iterdir() if _sealed(d) and _matches(d.name, suite, budget))


def _sealed(folder: Path) -> bool:
    """Whether ``folder`` is a job's sealed staging folder with its FINISHED record."""
    from harness.job import RECORD

    try:
        return json.loads((folder / RECORD).read_text()).get("job_id") == folder.name
    except (OSError, ValueError):
        return False


def _carry_resumes(files: list[Path], tmp: Path, before: Path | None, suite: str | None,
                   budget: str | None) -> int:
    """Copy the resume files and sealed folders ``files`` (and, from the earlier export ``before``, those of
    other suites and budgets) into the export being written at ``tmp``; the manifest lists them, each resume
    file with its step. Returns the number of resume files."""
    kept = [] if before is None or not (before / RESUME).is_dir() else [
        f for f in sorted((before / RESUME).iterdir())
        if not _matches(f.name if f.is_dir() else f.stem, suite, budget)]
    carried: dict[str, dict[str, int]] = {}
    sealed: list[str] = []
    for f in [*files, *kept]:
        if f.is_dir():
            shutil.copytree(f, tmp / RESUME / f.name)
            sealed.append(f.name)
            continue
        step = saved_step(f)
        if step is None:  # half-written or of another layout: nothing a training could go on from
            continue
        (tmp / RESUME).mkdir(exist_ok=True)
        shutil.copyfile(f, tmp / RESUME / f.name)
        carried[f.stem] = {"step": step, "bytes": f.stat().st_size}
    if carried or sealed:
        manifest = json.loads((tmp / MANIFEST).read_text())
        manifest["resume"] = dict(sorted(carried.items()))
        manifest["evaluated_before_the_stop"] = sorted(sealed)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return len(carried)


def _kept(dest: Path, suite: str | None, budget: str | None) -> list[tuple[str, dict[str, Any]]]:
    """The lines (as written, and read) of the export ``dest`` that an update of ``suite``'s runs (of
    ``budget``) keeps: every other suite's and budget's."""
    if not suite:
        raise TransferError("an update replaces one suite's runs in an export (and one budget's, with "
                            "--budget): name the suite with --suite")
    if not (dest / MANIFEST).is_file():
        raise TransferError(f"{dest}: no export to update (make one with `harness export --to {dest}`)")
    return [(line, run) for line, run in _read_lines(dest)
            if run["experiment"] != suite or (budget is not None and run["tags"].get("budget") != budget)]


def _record(run: dict[str, Any]) -> RunRecord:
    """An exported run as the tracker lists runs (each metric's last value)."""
    return RunRecord(run["run_id"], run["experiment"], run["status"], run["params"],
                     {k: v[-1][1] for k, v in run["metrics"].items() if v}, run["tags"])


def _write_export(tracker: Tracker, runs: list, tmp: Path, suite: str | None, budget: str | None,
                  max_artifact_bytes: int, previous: dict, others: list[tuple[str, dict[str, Any]]] | None,
                  dest: Path) -> tuple[int, int, int]:
    import tempfile

    from harness.report import carried

    (tmp / "artifacts").mkdir(parents=True)
    n_files = n_left = 0
    client = tracker.client
    entries = []
    for line, run in others or []:  # an update's other runs, byte for byte
        entries.append(((run["experiment"], run["tags"].get("job_id", ""), run["run_id"]), line))
        if (dest / "artifacts" / run["run_id"]).is_dir():
            shutil.copytree(dest / "artifacts" / run["run_id"], tmp / "artifacts" / run["run_id"])
        n_files, n_left = n_files + len(run.get("artifacts", [])), n_left + len(run.get("left_out", []))
    for r in runs:
        info = client.get_run(r.run_id)
        history = {key: [[m.step, m.value, m.timestamp] for m in client.get_metric_history(r.run_id, key)]
                   for key in sorted(info.data.metrics)}
        kept, left = _copy_artifacts(tracker, r.run_id, tmp / "artifacts" / r.run_id, max_artifact_bytes)
        n_files, n_left = n_files + len(kept), n_left + len(left)
        tags = {k: v for k, v in info.data.tags.items()
                if not k.startswith("mlflow.") or k == "mlflow.runName"}
        entries.append(((r.experiment, r.tags.get("job_id", ""), r.run_id), json.dumps({
            "run_id": r.run_id, "experiment": r.experiment, "status": info.info.status,
            "start_time": info.info.start_time, "end_time": info.info.end_time,
            "params": dict(sorted(info.data.params.items())), "tags": dict(sorted(tags.items())),
            "metrics": history, "artifacts": kept, "left_out": left}, sort_keys=True)))
    lines = [line for _, line in sorted(entries)]
    (tmp / RUNS_FILE).write_text("".join(line + "\n" for line in lines))
    everything = [*runs, *(_record(run) for _, run in others or [])]
    with tempfile.TemporaryDirectory(prefix="harness-facts-") as scratch:
        facts = carried.collect(runs, Path(scratch))
        # a dataset not on this machine, or only the kept runs', keeps the facts the earlier export carried
        facts += [f for k, f in previous.items()
                  if k in {carried.key_of(r) for r in everything} - {f.key for f in facts}]
        sources = carried.write(facts, tmp)
    before = json.loads((dest / MANIFEST).read_text()) if others is not None else {}
    (tmp / MANIFEST).write_text(json.dumps({
        "format": FORMAT, "exported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "runs": len(lines), "suite": before.get("suite", suite or "all"),
        "budget": before.get("budget", budget or "all"),
        "max_artifact_bytes": max_artifact_bytes, "artifacts": n_files, "left_out": n_left,
        **manifest_facts(everything, {f.key: f for f in facts}, sources)}, indent=1) + "\n")
    return len(lines), n_files, n_left


def manifest_facts(runs: list, facts: dict, sources: dict[str, str]) -> dict[str, Any]:
    """The manifest's account of the datasets: where each one's facts came from (``datasets``), and the lines
    that label runs trained on CPU-dependent data (``labels``, per suite and budget)."""
    from harness.report import carried

    out: dict[str, Any] = {"datasets": dict(sorted(sources.items()))}
    labels = [f"suite {s}, budget {b}: {line}" for (s, b), group in sorted(carried.groups(runs).items())
              for line in carried.labels(group, facts)]
    if labels:
        out["labels"] = labels
    return out


def _copy_artifacts(tracker: Tracker, run_id: str, dest: Path,
                    limit: int) -> tuple[list[str], list[list[Any]]]:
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
    return [run for _, run in _read_lines(src)]


def _read_lines(src: Path) -> list[tuple[str, dict[str, Any]]]:
    """Each run of an export folder as its line of ``runs.jsonl`` and as read, checked."""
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
        runs.append((line, run))
    return runs


def import_runs(tracker: Tracker, src: Path, staging_root: Path | None = None) -> ImportSummary:
    """Recreate the runs of the export ``src`` in ``tracker``'s store; a job already FINISHED there
    (or a run imported before) is skipped. With ``staging_root`` (a grid's: ``harness import`` gives
    ``results/staging``), the resume files the export carries go into its ``_resume/``, each unless the file
    there is of the same step or later; without, they stay where they are (a report reads the runs only)."""
    runs = read_export(src)
    resumes = _carried_resumes(Path(src))  # checked before anything is imported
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
    if staging_root is None:
        return ImportSummary(imported, skipped)
    return ImportSummary(imported, skipped, *_restore_resumes(resumes, Path(staging_root)))


def _carried_resumes(src: Path) -> list[tuple[Path, int]]:
    """The resume files an export carries, each with its step, and its sealed job folders (step -1); one
    that is neither is a TransferError."""
    out = []
    for f in sorted((src / RESUME).iterdir()) if (src / RESUME).is_dir() else []:
        if f.is_dir() and _sealed(f):
            out.append((f, -1))
            continue
        step = saved_step(f) if f.suffix == ".pt" and _matches(f.stem, None, None) else None
        if step is None:
            raise TransferError(f"{f}: not a resume file of a job of this harness (<job id>.pt, written by "
                                "a training) nor a job's sealed folder (<job id>/record.json)")
        out.append((f, step))
    return out


def _restore_resumes(files: list[tuple[Path, int]], staging_root: Path) -> tuple[int, int]:
    """Put carried resume files into the staging root (written to a temporary name, then moved: a grid
    reading the folder sees a whole file or none), and sealed job folders where the staging root has none;
    (resume files restored, resume files left out as the one there is as far on)."""
    restored = kept = 0
    for f, step in files:
        if step < 0:
            if not (staging_root / f.name).exists():
                staging_root.mkdir(parents=True, exist_ok=True)
                tmp_dir = staging_root / f".{f.name}.import"
                shutil.rmtree(tmp_dir, ignore_errors=True)
                shutil.copytree(f, tmp_dir)
                tmp_dir.replace(staging_root / f.name)
            continue
        target = staging_root / RESUME_DIR / f.name
        here = saved_step(target) if target.exists() else None
        if here is not None and here >= step:
            kept += 1
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{f.name}.import")
        shutil.copyfile(f, tmp)
        tmp.replace(target)
        restored += 1
    return restored, kept

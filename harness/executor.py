"""Run a grid of jobs on an executor: this process, a local pool of workers (``--workers``), or Ray.

Jobs that share a trained model (sampling variants) run as one task: trained once, evaluated per job.
Workers train and evaluate; the grid alone writes to the tracking store, one run at a time, as each
task ends. A job whose id already has a FINISHED run is skipped; a task whose model a FINISHED job of
the same training stored (a sampling variant added later, a suite that ``trains_with`` another) loads
that model instead of training it again.

Faults: a task whose worker process dies is run once more, then recorded FAILED with the reason; the
others go on. A grid claims each training while it runs it (``harness.claims``), so two grids on one
store never train one model twice: the second runs other work first, then waits, then skips what the
first finished. A run becomes FINISHED only after all its artifacts are in the store, so a grid killed
while logging leaves a RUNNING run, which the next grid to claim that job marks FAILED.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from harness.claims import Claims, claims_root
from harness.config import stable_hash
from harness.device import available_cores
from harness.job import PARTIAL, TrainedModel, job_tags, resume_path, sealed_record, train_key, trainer_name
from harness.registry import METHODS
from harness.resume import STAGING_ROOT
from harness.specs import JobSpec
from harness.tracking import ArtifactError, JobRecord, Tracker

EXECUTORS = ("local", "ray")
#: attempts of a task whose worker died (the first and one retry)
ATTEMPTS = 2


@dataclass
class GridSummary:
    total: int
    skipped: int
    finished: int
    failed: int
    failures: list[tuple[str, str]]


def group_tasks(jobs: list[JobSpec]) -> list[list[JobSpec]]:
    """Jobs that share a trained model form one task. Tasks with more evaluations, then methods
    with a costlier training step, start first, so that the pool does not end on one long task."""
    tasks: dict[tuple, list[JobSpec]] = {}
    for job in jobs:
        tasks.setdefault(train_key(job), []).append(job)

    def cost(task: list[JobSpec]) -> tuple[int, float]:
        return (len(task), METHODS.get(trainer_name(task[0])).relative_cost)

    return sorted(tasks.values(), key=cost, reverse=True)


@dataclass(frozen=True)
class ExecutorOptions:
    """How a grid runs its tasks: ``local`` (``workers`` processes; 1 runs in this process) or ``ray``
    (``address`` of a cluster, else a local instance; ``cpus_per_task`` CPUs each)."""

    executor: str = "local"
    address: str | None = None
    cpus_per_task: int = 1


def make_backend(options: ExecutorOptions, workers: int, staging_root: Path, device: str):
    cores = available_cores()
    if options.executor == "ray":
        from harness.ray_backend import RayBackend

        return RayBackend(options.address, options.cpus_per_task, staging_root, device)
    if options.executor != "local":
        raise ValueError(f"unknown executor {options.executor!r}; valid executors: {', '.join(EXECUTORS)}")
    from harness.backends import InProcess, LocalPool

    if workers == 1:
        return InProcess(staging_root, device, cores)
    return LocalPool(workers, max(1, cores // workers), staging_root, device)


def run_grid(jobs: list[JobSpec], tracker: Tracker, workers: int | None = None, rerun: bool = False,
             staging_root: Path | None = None, echo: Callable[[str], None] = print,
             device: str = "cpu", siblings: list[JobSpec] | None = None,
             options: ExecutorOptions = ExecutorOptions(), reuse_models: bool = False,
             rerun_before: int | None = None) -> GridSummary:
    """Run every job not yet FINISHED in the store (every job with ``rerun``; with ``rerun_before``, in ms
    since the epoch, every job without a FINISHED run started at that time or later) on ``device`` (cpu,
    cuda); returns how many finished and failed. A task loads the model of a FINISHED job among ``jobs`` and
    ``siblings`` (the jobs of the suite it trains with) that trained it, where that run stored one (with
    ``rerun_before``, a run started then or later); with ``rerun`` it trains again, and with either,
    ``reuse_models`` loads any.

    ``rerun`` starts every task from scratch (its resume file and sealed evaluations removed);
    ``rerun_before`` keeps those written at that time or later, so that a grid stopped part way, started again
    with the same time, goes on where it stopped."""
    done: set[str] = set()
    if not rerun:
        for s in sorted({j.suite for j in jobs}):
            done |= tracker.finished_job_ids(s, rerun_before)
    todo = [j for j in jobs if rerun or j.id not in done]
    echo(f"{len(jobs) - len(todo)} done, {len(todo)} to run")
    summary = GridSummary(len(jobs), len(jobs) - len(todo), 0, 0, [])
    if not todo:
        return summary
    staging_root = staging_root or STAGING_ROOT
    staging_root.mkdir(parents=True, exist_ok=True)
    tasks = group_tasks(todo)
    models = staging_root / f"_models-{os.getpid()}"  # this grid's own: another may stage beside it
    candidates = [*jobs, *(siblings or [])]
    since = None if reuse_models else rerun_before
    trained = {} if rerun and not reuse_models else _stored_models(tasks, candidates, tracker, models, since)
    if trained:
        echo(f"{len(trained)} of {len(tasks)} trainings loaded from finished runs: "
             + ", ".join(sorted({m.job_id for m in trained.values()})))
    workers = max(1, min(workers or available_cores(), len(tasks)))
    scheduler = _Scheduler(tasks, tracker, Claims(claims_root(tracker.uri, staging_root)), rerun, trained,
                           candidates, models, staging_root, summary, len(todo), echo, rerun_before, since)
    backend = make_backend(options, workers, staging_root, device)
    try:
        scheduler.run(backend)
    finally:
        backend.close()
        scheduler.claims.release_all()
        scheduler.overall.close()
        shutil.rmtree(models, ignore_errors=True)
        _clean(staging_root, sorted(scheduler.started))  # only what this grid ran: another's may be in flight
    return summary


def _claim_key(task: list[JobSpec]) -> str:
    return stable_hash(list(train_key(task[0])))


class _Scheduler:
    """Starts claimed tasks while the backend has free slots, records each as it ends, retries a task whose
    worker died once. Tasks another grid holds wait until nothing else is left."""

    def __init__(self, tasks: list[list[JobSpec]], tracker: Tracker, claims: Claims, rerun: bool,
                 trained: dict[int, TrainedModel], candidates: list[JobSpec], models: Path,
                 staging_root: Path, summary: GridSummary, n_todo: int, echo: Callable[[str], None],
                 rerun_before: int | None = None, models_since: int | None = None) -> None:
        self.tasks, self.tracker, self.claims, self.rerun = tasks, tracker, claims, rerun
        self.rerun_before, self.models_since = rerun_before, models_since
        self.trained, self.models, self.staging_root = trained, models, staging_root
        self.summary, self.n_todo, self.echo = summary, n_todo, echo
        self.keys = [_claim_key(task) for task in tasks]
        #: the candidates by training key, indexed once (a task looks up its siblings when it is claimed)
        self.by_key: dict[tuple, list[JobSpec]] = {}
        for job in candidates:
            self.by_key.setdefault(train_key(job), []).append(job)
        self.attempts: Counter[int] = Counter()
        #: ids of the jobs this grid started (its staging directories, removed at the end)
        self.started: set[str] = set()
        self.overall = tqdm(total=n_todo, position=0, desc="grid", unit="job", dynamic_ncols=True,
                            disable=None)

    def run(self, backend) -> None:
        pending = list(range(len(self.tasks)))
        running: set[int] = set()
        waiting_said = False
        while pending or running:
            for i in list(pending):
                if len(running) >= backend.slots:
                    break
                if not self.claims.acquire(self.keys[i]):
                    continue
                pending.remove(i)
                if self.attempts[i] == 0 and not self._claimed(i):
                    self.claims.release(self.keys[i])
                    continue
                backend.submit(i, self.tasks[i], self.trained.get(i))
                self.started.update(j.id for j in self.tasks[i])
                running.add(i)
            if not running:
                if not waiting_said:
                    self.echo(f"waiting for {len(pending)} training(s) another grid is running on this store")
                    waiting_said = True
                time.sleep(1.0)
                continue
            for i, result in backend.poll(timeout=1.0):
                running.discard(i)
                if not isinstance(result, list):
                    self.attempts[i] += 1
                    if self.attempts[i] < ATTEMPTS:
                        tqdm.write(f"retrying {self.tasks[i][0].id}: {result.reason}", file=sys.stderr)
                        pending.insert(0, i)  # its claim is still held
                        continue
                    reason = f"{result.reason}, on each of its {self.attempts[i]} attempts"
                    result = [JobRecord(j.id, j.suite, "FAILED", j.resolved(),
                                        tags={**job_tags(j), "failure_reason": reason})
                              for j in self.tasks[i]]
                for rec in result:
                    self._record(rec)
                self.claims.release(self.keys[i])

    def _claimed(self, i: int) -> bool:
        """Once a task is claimed, read the store again: a RUNNING run of its jobs is ended FAILED (under the
        claim no live grid is logging it: its grid was killed while logging); without ``--rerun``, jobs
        another grid finished meanwhile are dropped and a model another grid stored since is loaded; with it,
        the task's resume file and its jobs' sealed staging directories are removed (it trains and evaluates
        from the start); with ``rerun_before``, only FINISHED runs started at that time or later count, and
        only a resume file and sealed evaluations written before it are removed.
        False when nothing is left to run."""
        task = self.tasks[i]
        runs: dict[str, list[tuple[str, str, int]]] = {}
        for suite in sorted({j.suite for j in task}):
            runs.update(self.tracker.job_runs(suite, [j.id for j in task if j.suite == suite]))
        for job in task:
            for run_id, status, _ in runs.get(job.id, []):
                if status == "RUNNING":
                    self.tracker.end_failed(run_id, "orphaned: the grid logging it stopped before the run "
                                                    "was complete")
        if self.rerun:
            resume_path(self.staging_root, task[0]).unlink(missing_ok=True)
            for job in task:  # and its jobs' evaluations a died process left sealed
                shutil.rmtree(self.staging_root / job.id, ignore_errors=True)
            return True
        if self.rerun_before is not None:
            _drop_stale(self.staging_root, task, self.rerun_before)
        since = self.rerun_before or 0
        left = [job for job in task
                if not any(status == "FINISHED" and start >= since
                           for _, status, start in runs.get(job.id, []))]
        if len(left) < len(task):  # another grid finished them since this one started
            n = len(task) - len(left)
            self.summary.skipped += n
            self.overall.update(n)
            tqdm.write(f"{n} job(s) of {task[0].id} finished by another grid: skipped")
            self.tasks[i] = left
        # a model of this training stored since (by a job outside this task)
        if left and i not in self.trained:
            mine = {j.id for j in left}
            others = [c for c in self.by_key.get(train_key(left[0]), []) if c.id not in mine]
            found = (_stored_models([left], others, self.tracker, self.models, self.models_since) if others
                     else {})
            if found:
                self.trained[i] = found[0]
        return bool(left)

    def _record(self, rec: JobRecord) -> None:
        try:
            rec = _log(self.tracker, rec)
        finally:
            if rec.artifact_dir is not None:
                shutil.rmtree(rec.artifact_dir, ignore_errors=True)
        _count(self.summary, rec, self.n_todo)
        self.overall.update(1)


def _log(tracker: Tracker, rec: JobRecord) -> JobRecord:
    """Log a job; one whose artifacts cannot be stored is a FAILED run (and record) naming the path."""
    try:
        tracker.log_job(rec)
    except ArtifactError as e:
        return dataclasses.replace(rec, status="FAILED", tags={**rec.tags, "failure_reason": str(e)})
    return rec


def _drop_stale(staging_root: Path, task: list[JobSpec], before_ms: int) -> None:
    """Remove the task's resume file and its jobs' sealed evaluations where written before ``before_ms``: what
    a rerun from that time must not go on from (an older grid's, perhaps of other code)."""
    path = resume_path(staging_root, task[0])
    try:
        if path.stat().st_mtime * 1000 < before_ms:
            path.unlink()
    except FileNotFoundError:
        pass
    for job in task:
        rec = sealed_record(staging_root, job)
        if rec is not None and rec.end_ms < before_ms:
            shutil.rmtree(staging_root / job.id, ignore_errors=True)


def _stored_models(tasks: list[list[JobSpec]], candidates: list[JobSpec], tracker: Tracker,
                   dst: Path, since_ms: int | None = None) -> dict[int, TrainedModel]:
    """Task index -> the stored model of a FINISHED job with the task's training key (of a run started at
    ``since_ms`` or later, where given; its checkpoint downloaded into ``dst``);
    tasks with none are trained."""
    by_key: dict[tuple, list[JobSpec]] = {}
    for job in candidates:
        by_key.setdefault(train_key(job), []).append(job)
    finished: dict[str, dict[str, str]] = {}
    out = {}
    for i, task in enumerate(tasks):
        for job in by_key.get(train_key(task[0]), []):
            if job.suite not in finished:
                finished[job.suite] = tracker.finished_runs(job.suite, since_ms)
            run_id = finished[job.suite].get(job.id)
            if run_id and tracker.has_artifact(run_id, "model.pt"):
                path = tracker.download(run_id, "model.pt", dst / run_id)
                out[i] = TrainedModel(path, job.method, job.id, run_id)
                break
    return out


def _count(summary: GridSummary, rec: JobRecord, n_todo: int) -> None:
    """Add a logged job to the summary and print its line."""
    if rec.status == "FINISHED":
        summary.finished += 1
        tqdm.write(f"[{summary.finished + summary.failed}/{n_todo}] finished {rec.job_id} in "
                   f"{rec.metrics.get('job/seconds', 0):.0f} s")
    else:
        summary.failed += 1
        reason = rec.tags.get("failure_reason", "unknown")
        summary.failures.append((rec.job_id, reason))
        tqdm.write(f"FAILED {rec.job_id}: {reason}", file=sys.stderr)


def _clean(staging_root: Path, job_ids: list[str]) -> None:
    """Leave nothing half-written: remove this grid's staging directories (and the root once empty). Only
    its own: another grid running from the same directory stages its jobs beside them (removing the whole
    root would delete a concurrent grid's job mid-run)."""
    for job_id in job_ids:
        shutil.rmtree(staging_root / job_id, ignore_errors=True)
        shutil.rmtree(staging_root / f"{job_id}{PARTIAL}", ignore_errors=True)
    try:
        staging_root.rmdir()
    except OSError:  # not empty: another grid's jobs are in flight
        pass

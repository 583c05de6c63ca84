"""Run a grid of jobs: a local process pool (``--workers``), one progress bar for the grid.

Jobs that share a trained model (sampling variants) run as one task: trained once,
evaluated per job. Workers train and evaluate; the parent alone writes to the tracking store, one run at
a time, as each job ends. A job whose id already has a FINISHED run is skipped; a task whose model a
FINISHED job of the same training stored (a sampling variant added later, a suite that ``trains_with``
another) loads that model instead of training it again.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from harness.job import TrainedModel, job_tags, resume_path, run_task, train_key, trainer_name
from harness.registry import METHODS
from harness.specs import JobSpec
from harness.tracking import JobRecord, Tracker

_slot = 0


@dataclass
class GridSummary:
    total: int
    skipped: int
    finished: int
    failed: int
    failures: list[tuple[str, str]]


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity: a cluster's cpuset or ``taskset``), else all."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def _init_worker(lock, slots, threads: int) -> None:
    global _slot
    import torch

    torch.set_num_threads(threads)
    tqdm.set_lock(lock)
    _slot = slots.get()


def _job_bar(job: JobSpec, position: int) -> tuple[tqdm, Callable[[int, int, float], None]]:
    bar = tqdm(total=1, position=position, leave=False, desc=f"{trainer_name(job)}/{job.arch}/s{job.seed}",
               unit="step", dynamic_ncols=True, mininterval=0.5, disable=None)

    def progress(step: int, total: int, loss: float) -> None:
        if bar.total != total:
            bar.reset(total=total)
        bar.n = step
        if step % 25 == 0 or step == total:
            bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
            bar.refresh()

    return bar, progress


def _worker_run(task: list[JobSpec], staging_root: Path, device: str,
                trained: TrainedModel | None = None) -> list[JobRecord]:
    bar, progress = _job_bar(task[0], _slot + 1)
    try:
        return run_task(task, staging_root, progress, device, trained)
    finally:
        bar.close()


def group_tasks(jobs: list[JobSpec]) -> list[list[JobSpec]]:
    """Jobs that share a trained model form one task. Tasks with more evaluations, then methods
    with a costlier training step, start first, so that the pool does not end on one long task."""
    tasks: dict[tuple, list[JobSpec]] = {}
    for job in jobs:
        tasks.setdefault(train_key(job), []).append(job)

    def cost(task: list[JobSpec]) -> tuple[int, float]:
        return (len(task), METHODS.get(trainer_name(task[0])).relative_cost)

    return sorted(tasks.values(), key=cost, reverse=True)


Record = Callable[[JobRecord], None]


def run_grid(jobs: list[JobSpec], tracker: Tracker, workers: int | None = None, rerun: bool = False,
             staging_root: Path | None = None, echo: Callable[[str], None] = print,
             device: str = "cpu", siblings: list[JobSpec] | None = None) -> GridSummary:
    """Run every job not yet FINISHED in the store on ``device`` (cpu, cuda); returns how many finished
    and failed. A task loads the model of a FINISHED job among ``jobs`` and ``siblings`` (the jobs of the
    suite it trains with) that trained it, where that run stored one."""
    done: set[str] = set()
    if not rerun:
        for s in sorted({j.suite for j in jobs}):
            done |= tracker.finished_job_ids(s)
    todo = [j for j in jobs if rerun or j.id not in done]
    echo(f"{len(jobs) - len(todo)} done, {len(todo)} to run")
    summary = GridSummary(len(jobs), len(jobs) - len(todo), 0, 0, [])
    if not todo:
        return summary
    staging_root = staging_root or Path("results") / "staging"
    staging_root.mkdir(parents=True, exist_ok=True)
    tasks = group_tasks(todo)
    if rerun:  # train again from the start: a resume file of an earlier attempt is not used
        for task in tasks:
            resume_path(staging_root, task[0]).unlink(missing_ok=True)
    models = staging_root / f"_models-{os.getpid()}"  # this grid's own: another may stage beside it
    trained = {} if rerun else _stored_models(tasks, [*jobs, *(siblings or [])], tracker, models)
    if trained:
        echo(f"{len(trained)} of {len(tasks)} trainings loaded from finished runs: "
             + ", ".join(sorted({m.job_id for m in trained.values()})))
    cores = available_cores()
    workers = max(1, min(workers or cores, len(tasks)))
    overall = tqdm(total=len(todo), position=0, desc="grid", unit="job", dynamic_ncols=True, disable=None)

    def record(rec: JobRecord) -> None:
        try:
            tracker.log_job(rec)
        finally:
            if rec.artifact_dir is not None:
                shutil.rmtree(rec.artifact_dir, ignore_errors=True)
        _count(summary, rec, len(todo))
        overall.update(1)

    try:
        if workers == 1:
            _run_in_process(tasks, staging_root, cores, record, device, trained)
        else:
            _run_in_pool(tasks, staging_root, workers, cores, record, device, trained)
    finally:
        overall.close()
        shutil.rmtree(models, ignore_errors=True)
        _clean(staging_root, [j.id for j in todo])
    return summary


def _stored_models(tasks: list[list[JobSpec]], candidates: list[JobSpec], tracker: Tracker,
                   dst: Path) -> dict[int, TrainedModel]:
    """Task index -> the stored model of a FINISHED job with the task's training key (its checkpoint
    downloaded into ``dst``); tasks with none are trained."""
    by_key: dict[tuple, list[JobSpec]] = {}
    for job in candidates:
        by_key.setdefault(train_key(job), []).append(job)
    finished: dict[str, dict[str, str]] = {}
    out = {}
    for i, task in enumerate(tasks):
        for job in by_key.get(train_key(task[0]), []):
            if job.suite not in finished:
                finished[job.suite] = tracker.finished_runs(job.suite)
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


def _run_in_process(tasks: list[list[JobSpec]], staging_root: Path, cores: int, record: Record,
                    device: str = "cpu", trained: dict[int, TrainedModel] | None = None) -> None:
    import torch

    torch.set_num_threads(cores)
    for i, task in enumerate(tasks):
        bar, progress = _job_bar(task[0], 1)
        try:
            recs = run_task(task, staging_root, progress, device, (trained or {}).get(i))
        finally:
            bar.close()
        for rec in recs:
            record(rec)


def _run_in_pool(tasks: list[list[JobSpec]], staging_root: Path, workers: int, cores: int, record: Record,
                 device: str = "cpu", trained: dict[int, TrainedModel] | None = None) -> None:
    """Tasks in a spawn pool of ``workers`` processes, ``cores // workers`` torch threads each; the
    parent records each task's jobs as it ends. A dead worker fails its task only."""
    ctx = mp.get_context("spawn")
    slots = ctx.Queue()
    lock = ctx.RLock()  # bars of all processes share one lock of the spawn context
    tqdm.set_lock(lock)
    for i in range(workers):
        slots.put(i)
    threads = max(1, cores // workers)
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(lock, slots, threads)) as pool:
        pending: dict[Future, list[JobSpec]] = {
            pool.submit(_worker_run, t, staging_root, device, (trained or {}).get(i)): t for i, t in enumerate(tasks)}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    task = pending.pop(fut)
                    try:
                        recs = fut.result()
                    except Exception as e:  # noqa: BLE001  (a dead worker fails its task only)
                        reason = f"worker died: {type(e).__name__}: {e}"
                        recs = [JobRecord(j.id, j.suite, "FAILED", j.resolved(),
                                          tags={**job_tags(j), "failure_reason": reason}) for j in task]
                    for rec in recs:
                        record(rec)
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _clean(staging_root: Path, job_ids: list[str]) -> None:
    """Leave nothing half-written: remove this grid's staging directories (and the root once empty). Only
    its own: another grid running from the same directory stages its jobs beside them (a whole-root
    removal deleted a concurrent grid's job mid-run, measured)."""
    for job_id in job_ids:
        shutil.rmtree(staging_root / job_id, ignore_errors=True)
    try:
        staging_root.rmdir()
    except OSError:  # not empty: another grid's jobs are in flight
        pass

"""Where a grid's tasks run: in the grid's own process, in a local pool of worker processes, or on Ray.

Every backend takes tasks (``submit``) and hands back each ended one (``poll``) as its job records, or
as a ``WorkerLost`` when the process running it died (killed, out of memory): the grid retries such a
task once and then records it FAILED with the reason. Workers never write to the tracking store.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import signal
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Protocol

from tqdm import tqdm

from harness.job import TrainedModel, run_task, trainer_name
from harness.specs import JobSpec
from harness.tracking import JobRecord


class ExecutorError(RuntimeError):
    """The executor cannot start (Ray missing, a cluster that cannot be reached or lacks a GPU)."""


@dataclass(frozen=True)
class WorkerLost:
    """The process running a task ended without handing back its records."""

    reason: str


Result = list[JobRecord] | WorkerLost


class Backend(Protocol):
    #: tasks that may run at once
    slots: int

    def submit(self, key: int, task: list[JobSpec], trained: TrainedModel | None) -> None: ...

    def poll(self, timeout: float) -> list[tuple[int, Result]]: ...

    def close(self) -> None: ...


def job_bar(job: JobSpec, position: int,
            bar_type: Callable[..., Any] = tqdm) -> tuple[Any, Callable[[int, int, float], None]]:
    """A task's training bar and the progress callback that moves it."""
    desc = f"{trainer_name(job)}/{job.arch}/s{job.seed}"
    if bar_type is tqdm:
        bar = tqdm(total=1, position=position, leave=False, desc=desc, unit="step", dynamic_ncols=True,
                   mininterval=0.5, disable=None)
    else:
        bar = bar_type(total=1, position=position, desc=desc, unit="step")
    state = {"n": 0}

    def progress(step: int, total: int, loss: float) -> None:
        if bar.total != total:  # the step count is known once training starts
            bar.total = total
        if step % 25 == 0 or step == total:
            bar.update(step - state["n"])
            state["n"] = step
            bar.set_description(f"{desc} loss {loss:.4f}")

    return bar, progress


class InProcess:
    """One task at a time, in the grid's own process, with all the cores (``--workers 1``)."""

    slots = 1

    def __init__(self, staging_root: Path, device: str, threads: int) -> None:
        import torch

        torch.set_num_threads(threads)
        self.staging_root, self.device = staging_root, device
        self._queue: list[tuple[int, list[JobSpec], TrainedModel | None]] = []

    def submit(self, key: int, task: list[JobSpec], trained: TrainedModel | None) -> None:
        self._queue.append((key, task, trained))

    def poll(self, timeout: float) -> list[tuple[int, Result]]:
        if not self._queue:
            return []
        key, task, trained = self._queue.pop(0)
        return [(key, _run_with_bar(task, self.staging_root, self.device, trained, 1))]

    def close(self) -> None:
        self._queue.clear()


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when its parent dies (a killed grid leaves no worker training on
    into the staging directory its next run uses)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: workers end when their pipe closes
        pass


def _pool_worker(conn: Connection, lock: Any, slot: int, threads: int, staging_root: Path,
                 device: str) -> None:
    """A worker process: run each task it is sent and send its records back, until told to stop."""
    _die_with_parent()
    import torch

    torch.set_num_threads(threads)
    tqdm.set_lock(lock)
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the grid is gone
            return
        if msg is None:
            return
        key, task, trained = msg
        conn.send((key, _run_with_bar(task, staging_root, device, trained, slot + 1)))


def _run_with_bar(task: list[JobSpec], staging_root: Path, device: str, trained: TrainedModel | None,
                  position: int) -> Result:
    """Run a task under its training bar; an exception out of ``run_task`` (which records a failing job
    itself: this is a bug, or a staging directory that cannot be written) is a lost task, tried again once."""
    bar, progress = job_bar(task[0], position)
    try:
        return run_task(task, staging_root, progress, device, trained)
    except Exception as e:  # noqa: BLE001
        traceback.print_exc()
        return WorkerLost(f"the task raised {type(e).__name__}: {e}"[:2000])
    finally:
        bar.close()


def describe_exit(code: int | None) -> str:
    if code is None:
        return "it stopped answering"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class LocalPool:
    """``workers`` spawned processes, ``threads`` torch threads each, one task at a time each. A worker that
    dies is attributed to its task alone (``WorkerLost``) and replaced; the others go on."""

    def __init__(self, workers: int, threads: int, staging_root: Path, device: str) -> None:
        self.slots = workers
        self._ctx = mp.get_context("spawn")
        self._lock = self._ctx.RLock()  # the bars of all processes share one lock of the spawn context
        tqdm.set_lock(self._lock)
        self._args = (threads, staging_root, device)
        self._workers: list[tuple[Any, Connection] | None] = [None] * workers
        self._busy: dict[int, int] = {}  # slot -> task key

    def _start(self, slot: int) -> tuple[Any, Connection]:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_pool_worker, args=(child, self._lock, slot, *self._args),
                                 name=f"harness-worker-{slot}")
        proc.start()
        child.close()
        self._workers[slot] = (proc, parent)
        return proc, parent

    def submit(self, key: int, task: list[JobSpec], trained: TrainedModel | None) -> None:
        slot = next(s for s in range(self.slots) if s not in self._busy)
        worker = self._workers[slot]
        if worker is None or not worker[0].is_alive():
            worker = self._start(slot)
        try:
            worker[1].send((key, task, trained))
        except OSError:  # it died idle, after the check: a fresh one takes the task
            self._retire(slot)
            self._start(slot)[1].send((key, task, trained))
        self._busy[slot] = key

    def _retire(self, slot: int) -> None:
        worker = self._workers[slot]
        if worker is not None:
            proc, conn = worker
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()
            proc.close()
        self._workers[slot] = None

    def poll(self, timeout: float) -> list[tuple[int, Result]]:
        if not self._busy:
            return []
        handles = {}
        for slot in self._busy:
            proc, conn = self._workers[slot]
            handles[conn] = handles[proc.sentinel] = slot
        out = []
        for slot in sorted({handles[h] for h in wait(list(handles), timeout)}):
            proc, conn = self._workers[slot]
            key = self._busy.pop(slot)
            try:
                if conn.poll():
                    got_key, result = conn.recv()
                    out.append((got_key, result))
                    continue
            except Exception:  # noqa: BLE001, S110  (EOF, a message cut off by the death: the worker is lost)
                pass
            proc.join(timeout=5)
            out.append((key, WorkerLost(f"worker process died ({describe_exit(proc.exitcode)})")))
            self._retire(slot)
        return out

    def close(self) -> None:
        for worker in self._workers:
            if worker is None:
                continue
            _, conn = worker
            try:
                conn.send(None)
            except OSError:
                pass
        for slot in range(self.slots):
            self._retire(slot)
        self._busy.clear()

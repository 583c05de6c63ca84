"""Tasks as Ray tasks (``harness run --executor ray``): a local Ray instance with this machine's cores, or
an existing cluster (``--address``).

Each task declares what it needs (``--cpus-per-task`` CPUs, and one GPU when the grid runs on cuda).
Nothing travels through a shared disk: a stored model goes to the worker as bytes, and the worker hands
back its jobs' records with the files of their staging directories, which the grid writes into its own
staging directory before logging. The grid stays the only writer to the tracking store. Ray retries
nothing itself: a task whose worker died comes back as ``WorkerLost`` and the grid retries it once, as
with the local pool.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from harness.backends import ExecutorError, Result, WorkerLost
from harness.job import TrainedModel, run_task
from harness.specs import JobSpec
from harness.tracking import JobRecord

#: files travel as {path relative to the job's staging directory: bytes}
Files = dict[str, bytes]


def _pack(directory: Path) -> Files:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file()}


def _unpack(files: Files, directory: Path) -> None:
    shutil.rmtree(directory, ignore_errors=True)
    for rel, data in files.items():
        path = directory / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def _worker_staging(preferred: str) -> Path:
    """The grid's staging path where this node can write it (one machine: the same folder, so a retried task
    finds its resume file), else a folder of this node's own."""
    for candidate in (Path(preferred), Path(tempfile.gettempdir()) / "harness-ray-staging"):
        try:
            candidate.mkdir(parents=True, exist_ok=True)
            if os.access(candidate, os.W_OK):
                return candidate
        except OSError:
            continue
    raise OSError(f"no writable staging directory on this Ray node (tried {preferred})")


def _ray_task(task: list[JobSpec], staging: str, device: str, threads: int, model_bytes: bytes | None,
              trained: tuple[str, str, str] | None, bars: bool) -> list[tuple[JobRecord, Files]]:
    """Runs on a Ray worker: the task, then its records with their staged files (the folders removed)."""
    import torch

    from harness.backends import job_bar

    torch.set_num_threads(threads)
    root = _worker_staging(staging)
    model = None
    tmp = None
    if trained is not None and model_bytes is not None:
        method, job_id, run_id = trained
        tmp = Path(tempfile.mkdtemp(prefix="harness-model-"))
        (tmp / "model.pt").write_bytes(model_bytes)
        model = TrainedModel(tmp / "model.pt", method, job_id, run_id)
    ray_tqdm = None
    if bars:  # bars drawn by the driver, as the local pool's are (not into a log file)
        try:
            from ray.experimental.tqdm_ray import tqdm as ray_tqdm
        except ImportError:  # an older Ray: no bars from workers
            pass
    bar, progress = job_bar(task[0], 0, ray_tqdm) if ray_tqdm is not None else (None, None)
    try:
        records = run_task(task, root, progress, device, model)
    finally:
        if bar is not None:
            bar.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    out = []
    for rec in records:
        files = _pack(rec.artifact_dir) if rec.artifact_dir is not None and rec.artifact_dir.exists() else {}
        if rec.artifact_dir is not None:
            shutil.rmtree(rec.artifact_dir, ignore_errors=True)
        rec.artifact_dir = None
        out.append((rec, files))
    return out


class RayBackend:
    """Tasks on a Ray cluster; ``slots`` is how many of them the cluster's CPUs (or GPUs) run at once."""

    def __init__(self, address: str | None, cpus_per_task: int, staging_root: Path, device: str) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorError("Ray is not installed: pip install -e '.[ray]'") from None
        self.ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True,
                                      "configure_logging": False}
            try:
                if address:
                    ray.init(address=address, **kwargs)
                else:
                    # Ray starts its workers at niceness 15, behind any other work on the machine
                    ray.init(_system_config={"worker_niceness": 0}, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise ExecutorError(f"cannot start Ray{f' at {address}' if address else ''}: "
                                    f"{first[:300]}") from None
        cluster = ray.cluster_resources()
        cpus = int(cluster.get("CPU", 1))
        self.gpus = 1 if device.startswith("cuda") else 0
        if self.gpus and not cluster.get("GPU"):
            if self._started:
                ray.shutdown()
            raise ExecutorError("the grid runs on cuda, but the Ray cluster has no GPU")
        self.slots = max(1, cpus // cpus_per_task)
        if self.gpus:
            self.slots = min(self.slots, int(cluster["GPU"]))
        self.cpus_per_task, self.staging_root, self.device = cpus_per_task, staging_root, device
        self._remote = ray.remote(_ray_task).options(num_cpus=cpus_per_task, num_gpus=self.gpus,
                                                     max_retries=0)
        self._refs: dict[Any, int] = {}

    def submit(self, key: int, task: list[JobSpec], trained: TrainedModel | None) -> None:
        # the checkpoint as a top-level argument: Ray hands the worker its bytes (a ref inside a tuple stays a
        # ref)
        model = None if trained is None else self.ray.put(trained.path.read_bytes())
        about = None if trained is None else (trained.method, trained.job_id, trained.run_id)
        ref = self._remote.remote(task, str(self.staging_root.resolve()), self.device, self.cpus_per_task,
                                  model, about, sys.stderr.isatty())
        self._refs[ref] = key

    def poll(self, timeout: float) -> list[tuple[int, Result]]:
        if not self._refs:
            return []
        # back as soon as one ends, so no slot waits for the timeout, with any others that ended by then
        ready, rest = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        if ready and rest:
            ready += self.ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        out: list[tuple[int, Result]] = []
        for ref in ready:
            key = self._refs.pop(ref)
            try:
                packed = self.ray.get(ref)
            except (self.ray.exceptions.WorkerCrashedError, self.ray.exceptions.NodeDiedError,
                    self.ray.exceptions.OutOfMemoryError, self.ray.exceptions.LocalRayletDiedError) as e:
                out.append((key, WorkerLost(f"Ray worker died ({type(e).__name__})")))
                continue
            except self.ray.exceptions.RayError as e:  # the task raised: a bug, not a failing job
                first = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                out.append((key, WorkerLost(f"Ray task failed: {first[:500]}")))
                continue
            try:
                for rec, files in packed:
                    if files:
                        rec.artifact_dir = self.staging_root / rec.job_id
                        _unpack(files, rec.artifact_dir)
            except OSError as e:
                # a full disk, an unwritable staging directory: the task is tried again, then FAILED
                out.append((key, WorkerLost(f"cannot write the task's files at {e.filename}: {e.strerror}")))
                continue
            out.append((key, [rec for rec, _ in packed]))
        return out

    def close(self) -> None:
        for ref in self._refs:
            self.ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            self.ray.shutdown()

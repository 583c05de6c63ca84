"""MLflow tracking: the only module that imports mlflow.

One experiment per suite, one run per job. The default store is a SQLite file,
``sqlite:///results/mlflow.db`` relative to the working directory, with artifacts
under ``results/artifacts``; ``--tracking-uri`` or ``MLFLOW_TRACKING_URI`` override
it (a server URI works the same). Only the parent process writes, one run at a
time, so concurrent workers never contend for the SQLite file.
"""

from __future__ import annotations

import contextlib
import functools
import os
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

DEFAULT_RESULTS = Path("results")
#: prefix of the stepped metrics of learning curves (their x: training samples seen)
CURVE = "curve/"


class TrackingError(RuntimeError):
    """The tracking store cannot be used (unwritable path, unreachable server)."""


class ArtifactError(TrackingError):
    """A job's artifacts could not be stored: its run was ended FAILED with this reason."""


def default_uri() -> str:
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    return "sqlite:///" + str((DEFAULT_RESULTS / "mlflow.db").resolve())


def sqlite_path(uri: str) -> Path | None:
    if uri.startswith("sqlite:///"):
        return Path(uri[len("sqlite:///"):])
    return None


#: the tag of an imported run naming its id in the export it came from (``harness.transfer``)
IMPORTED_FROM = "imported_from"


def superseding(runs: list) -> dict[str, str]:
    """Job id -> run id of its latest FINISHED run (by start time, then run id) among MLflow ``runs``: the one
    that supersedes the job's earlier FINISHED runs (a ``--rerun``)."""
    done = sorted((r for r in runs if r.info.status == "FINISHED" and "job_id" in r.data.tags),
                  key=lambda r: (r.info.start_time or 0, r.info.run_id))
    return {r.data.tags["job_id"]: r.info.run_id for r in done}


@dataclass
class RunRecord:
    """A tracked run, flattened: what ``results/runs.csv`` and the reports are built from."""

    run_id: str
    experiment: str
    status: str
    params: dict[str, str]
    metrics: dict[str, float]
    tags: dict[str, str]
    artifact_uri: str = ""

    @property
    def origin(self) -> str:
        """The run's id where it was made: the export's id of a run imported from one (``imported_from``),
        else this store's. Reports name runs by it, so a page built from an export names the runs that export
        lists, and the same runs give the same report (its intervals are seeded by these ids)."""
        return self.tags.get(IMPORTED_FROM) or self.run_id


@dataclass
class JobRecord:
    """What a finished (or failed) job hands to the tracker."""

    job_id: str
    suite: str
    status: str  # FINISHED or FAILED
    params: dict[str, Any]
    metrics: dict[str, float] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    artifact_dir: Path | None = None
    #: stepped metrics (learning curves): name -> [(training samples seen, value)], logged as ``curve/<name>``
    series: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    #: wall-clock start (its task's) and end of the job, ms since the epoch (0: when it is logged)
    start_ms: int = 0
    end_ms: int = 0


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested config -> MLflow params ('method_config.n_timesteps': '50')."""
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = str(v)
    return out


@functools.lru_cache(maxsize=1)
def environment_tags() -> dict[str, str]:
    """git sha and the versions a number depends on."""
    tags = {}
    for pkg in ("torch", "numpy", "scipy", "mujoco", "gymnasium", "gymnasium-robotics", "mlflow", "pot",
                "scikit-learn"):
        try:
            tags[f"version.{pkg}"] = version(pkg)
        except PackageNotFoundError:
            tags[f"version.{pkg}"] = "not installed"
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=False).stdout.strip()
        tags["git_sha"] = (sha or "unknown") + ("-dirty" if sha and dirty else "")
    except (OSError, subprocess.SubprocessError):
        tags["git_sha"] = "unknown"
    return tags


def source_tags(git_sha: str) -> dict[str, str]:
    """MLflow's standard source tags: the commit (without ``-dirty``), the entry point, the user."""
    import getpass

    from mlflow.utils.mlflow_tags import (
        MLFLOW_GIT_COMMIT,
        MLFLOW_SOURCE_NAME,
        MLFLOW_SOURCE_TYPE,
        MLFLOW_USER,
    )

    tags = {MLFLOW_SOURCE_NAME: "harness", MLFLOW_SOURCE_TYPE: "LOCAL"}
    try:
        tags[MLFLOW_USER] = getpass.getuser()
    except (KeyError, OSError):  # no user name in this environment
        pass
    if git_sha and git_sha != "unknown":
        tags[MLFLOW_GIT_COMMIT] = git_sha.removesuffix("-dirty")
    return tags


def dataset_input(name: str, fingerprint: str) -> Any:
    """The training set as an MLflow run input (``mlflow.data``): its name, digest = its fingerprint."""
    import json

    from mlflow.entities import Dataset, DatasetInput, InputTag

    return DatasetInput(Dataset(name=name, digest=fingerprint, source_type="local",
                                source=json.dumps({"dataset": name, "fingerprint": fingerprint})),
                        tags=[InputTag("mlflow.data.context", "training")])


@contextlib.contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    """An exclusive advisory lock (``fcntl.flock``) on ``path``, held for the block; created if missing."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class Tracker:
    """A connection to one tracking store."""

    def __init__(self, uri: str | None = None) -> None:
        self.uri = uri or default_uri()
        self._client = None

    def check(self) -> None:
        """Fail fast, with one clear line, if the store cannot be written or reached."""
        path = sqlite_path(self.uri)
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise TrackingError(f"cannot create the tracking directory {path.parent}: "
                                    f"{e.strerror}") from None
            target = path if path.exists() else path.parent
            if not os.access(target, os.W_OK):
                raise TrackingError(f"the tracking store {target} is not writable")
            return
        # a server that is not there fails at once, not after MLflow's minutes of retries; for this check only
        # (a long grid keeps MLflow's retries against a passing network error)
        quick = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10"}
        saved = {k: os.environ.get(k) for k in quick}
        if self.uri.startswith(("http://", "https://")):
            for k, v in quick.items():
                os.environ.setdefault(k, v)
        try:
            self.client.search_experiments(max_results=1)
        except Exception as e:  # noqa: BLE001  (any failure means unusable)
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise TrackingError(f"cannot reach the tracking store {self.uri}: {first[:200]}") from None
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    @property
    def client(self):
        if self._client is None:
            import logging

            os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
            from mlflow.tracking import MlflowClient

            for name in ("alembic", "mlflow"):
                logging.getLogger(name).setLevel(logging.WARNING)

            path = sqlite_path(self.uri)
            if path is None:
                self._client = MlflowClient(tracking_uri=self.uri)
                return self._client
            # MLflow creates and migrates a SQLite store's schema on first use, and two processes doing it at
            # once leave a half-migrated store: one at a time, under a lock beside the file
            with _file_lock(path.with_name(path.name + ".lock")):
                client = MlflowClient(tracking_uri=self.uri)
                client.search_experiments(max_results=1)
            self._client = client
        return self._client

    def experiment_id(self, suite: str, create: bool = True) -> str | None:
        exp = self.client.get_experiment_by_name(suite)
        if exp is not None:
            return exp.experiment_id
        if not create:
            return None
        artifact_location = None
        path = sqlite_path(self.uri)
        if path is not None:
            artifact_location = (path.parent / "artifacts" / suite).resolve().as_uri()
        try:
            return self.client.create_experiment(suite, artifact_location=artifact_location)
        except Exception:  # another process made it first: use theirs
            exp = self.client.get_experiment_by_name(suite)
            if exp is None:
                raise
            return exp.experiment_id

    def _runs(self, experiment_id: str, filter_string: str = "") -> Iterator[Any]:
        token = None
        while True:
            page = self.client.search_runs([experiment_id], filter_string=filter_string, max_results=5000,
                                           page_token=token)
            yield from page
            token = page.token
            if not token:
                return

    def finished_job_ids(self, suite: str, since_ms: int | None = None) -> set[str]:
        return set(self.finished_runs(suite, since_ms))

    def finished_runs(self, suite: str, since_ms: int | None = None) -> dict[str, str]:
        """Job id -> run id of the suite's FINISHED runs (the latest, where a job ran twice); only those that
        started at ``since_ms`` (ms since the epoch) or later, where given."""
        exp = self.experiment_id(suite, create=False)
        if exp is None:
            return {}
        since = f" and attributes.start_time >= {int(since_ms)}" if since_ms is not None else ""
        return superseding(list(self._runs(exp, f"attributes.status = 'FINISHED'{since}")))

    def job_runs(self, suite: str, job_ids: list[str]) -> dict[str, list[tuple[str, str, int]]]:
        """Job id -> [(run id, status, start time in ms)] of the suite's runs of these jobs, oldest first (one
        small query per job: a grid asks this before each task it starts)."""
        exp = self.experiment_id(suite, create=False)
        if exp is None:
            return {}
        out: dict[str, list[tuple[str, str, int]]] = {}
        for job_id in job_ids:
            quoted = job_id.replace("'", "\\'")
            for r in sorted(self._runs(exp, f"tags.job_id = '{quoted}'"),
                            key=lambda r: r.info.start_time or 0):
                out.setdefault(job_id, []).append((r.info.run_id, r.info.status, r.info.start_time or 0))
        return out

    def end_failed(self, run_id: str, reason: str) -> None:
        """End a run FAILED with ``reason`` (an orphan: its grid stopped while logging it)."""
        self.client.set_tag(run_id, "failure_reason", reason)
        self.client.set_terminated(run_id, status="FAILED")

    def log_metrics(self, run_id: str, metrics: dict[str, float]) -> None:
        """Log values to a (finished) run; each becomes the metric's latest value."""
        from mlflow.entities import Metric
        from mlflow.utils.time import get_current_time_millis

        now = get_current_time_millis()
        self.client.log_batch(run_id, metrics=[Metric(k, float(v), now, 0) for k, v in metrics.items()])

    def set_tag(self, run_id: str, key: str, value: str) -> None:
        self.client.set_tag(run_id, key, value)

    def has_artifact(self, run_id: str, path: str) -> bool:
        """Whether a run holds an artifact at ``path`` (runs imported from an export lack their
        checkpoints)."""
        return any(f.path == path for f in self.client.list_artifacts(run_id))

    def log_job(self, rec: JobRecord) -> str:
        """Create one run holding everything the job produced; returns its run id."""
        from mlflow.entities import Metric, Param
        from mlflow.utils.time import get_current_time_millis

        exp = self.experiment_id(rec.suite)
        env_tags = environment_tags()
        tags = {"job_id": rec.job_id, "suite": rec.suite, **env_tags, **source_tags(env_tags["git_sha"]),
                **rec.tags}
        now = get_current_time_millis()
        end = rec.end_ms or now
        run = self.client.create_run(exp, run_name=rec.job_id, tags=tags, start_time=rec.start_ms or end)
        rid = run.info.run_id
        try:
            params = [Param(k, v[:6000]) for k, v in flatten(rec.params).items()]
            metrics = [Metric(k, float(v), end, 0) for k, v in rec.metrics.items()]
            metrics += [Metric(f"{CURVE}{k}", float(v), end, int(step)) for k, pts in rec.series.items()
                        for step, v in pts]
            for i in range(0, max(len(params), len(metrics)), 100):
                self.client.log_batch(rid, metrics=metrics[i : i + 100], params=params[i : i + 100])
            if rec.tags.get("dataset_fingerprint"):
                self.client.log_inputs(rid, datasets=[dataset_input(rec.tags.get("dataset", "?"),
                                                                    rec.tags["dataset_fingerprint"])])
            if rec.artifact_dir is not None and not rec.artifact_dir.exists():
                reason = f"the staged files at {rec.artifact_dir} are missing"
                self.client.set_tag(rid, "failure_reason", reason)
                self.client.set_terminated(rid, status="FAILED", end_time=end)
                raise ArtifactError(reason)
            if rec.artifact_dir is not None:
                try:
                    self.client.log_artifacts(rid, str(rec.artifact_dir))
                except Exception as e:  # noqa: BLE001  (any failure to store them fails the run, not the grid)
                    where = getattr(e, "filename", None) or run.info.artifact_uri
                    why = (getattr(e, "strerror", None) or str(e).strip().splitlines()[0][:300]
                           or type(e).__name__)
                    reason = f"cannot store the artifacts at {where}: {why}"
                    self.client.set_tag(rid, "failure_reason", reason)
                    self.client.set_terminated(rid, status="FAILED", end_time=end)
                    raise ArtifactError(reason) from None
        except ArtifactError:
            raise
        except BaseException:
            self.client.set_terminated(rid, status="FAILED")
            raise
        self.client.set_terminated(rid, status=rec.status, end_time=end)
        return rid

    def log_run(self, suite: str, tags: dict[str, str], params: dict[str, str],
                metrics: dict[str, list[list[float]]], status: str, start_time: int | None = None,
                end_time: int | None = None, artifact_dir: Path | None = None) -> str:
        """Recreate a run as it was recorded elsewhere (``harness import``): its tags, params, every metric
        point ``[step, value, timestamp]``, artifacts and times; returns the new run id."""
        from mlflow.entities import Metric, Param

        run = self.client.create_run(self.experiment_id(suite), start_time=start_time, tags=tags,
                                     run_name=tags.get("mlflow.runName") or tags.get("job_id") or None)
        rid = run.info.run_id
        try:
            ps = [Param(k, v) for k, v in params.items()]
            ms = [Metric(k, float(v), int(ts), int(step)) for k, pts in metrics.items()
                  for step, v, ts in pts]
            for i in range(0, max(len(ps), len(ms), 1), 100):
                self.client.log_batch(rid, metrics=ms[i : i + 100], params=ps[i : i + 100])
            if tags.get("dataset_fingerprint"):
                self.client.log_inputs(rid, datasets=[dataset_input(tags.get("dataset", "?"),
                                                                    tags["dataset_fingerprint"])])
            if artifact_dir is not None:
                self.client.log_artifacts(rid, str(artifact_dir))
        except BaseException:
            self.client.set_terminated(rid, status="FAILED")
            raise
        self.client.set_terminated(rid, status=status, end_time=end_time)
        return rid

    def runs(self, suite: str | None = None, status: str | None = "FINISHED",
             superseded: bool = False) -> list[RunRecord]:
        """Every run (of one suite, or all), flattened. Of a job with several FINISHED runs (``--rerun``) only
        the latest (by start time) is listed unless ``superseded``: the earlier ones stay in the store,
        superseded."""
        exps = self.client.search_experiments()
        out = []
        for exp in exps:
            if suite is not None and exp.name != suite:
                continue
            filt = f"attributes.status = '{status}'" if status else ""
            found = [r for r in self._runs(exp.experiment_id, filt) if "job_id" in r.data.tags]
            if not superseded:
                latest = superseding(found)
                found = [r for r in found
                         if r.info.status != "FINISHED" or latest[r.data.tags["job_id"]] == r.info.run_id]
            for r in found:
                # a curve's latest point is no result of the run: curves are read with curve()
                metrics = {k: v for k, v in r.data.metrics.items() if not k.startswith(CURVE)}
                out.append(RunRecord(r.info.run_id, exp.name, r.info.status, dict(r.data.params),
                                     metrics, dict(r.data.tags), r.info.artifact_uri))
        return out

    def curve(self, run_id: str, name: str) -> list[tuple[int, float]]:
        """A run's stepped metric ``curve/<name>``: (training samples seen, value), in step order."""
        return sorted((m.step, m.value) for m in self.client.get_metric_history(run_id, f"{CURVE}{name}"))

    def download(self, run_id: str, path: str, dst: Path) -> Path:
        dst.mkdir(parents=True, exist_ok=True)
        return Path(self.client.download_artifacts(run_id, path, str(dst)))

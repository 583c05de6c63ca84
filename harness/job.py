"""A task: load data, fit once under the budget, evaluate each of its jobs, hand back records.

A task is the jobs that share one trained model (a method and its sampling variants, or
a CFG model at several guidance weights). It runs inside a worker process (or in-process
with one worker) and never raises for a failing job: the failure becomes a FAILED
record with its reason, so the grid goes on.
"""

from __future__ import annotations

import dataclasses
import filecmp
import json
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from harness.api import Dataset, EnergyFn, EnergyModel, Env, Policy
from harness.config import stable_hash
from harness.device import compute_tags, describe_device
from harness.registry import ENVS, METHODS, SUITES
from harness.resume import RESUME_DIR, ResumeFile
from harness.specs import JobSpec, budget_of
from harness.timing import time_sampling
from harness.tracking import JobRecord

#: fixed evaluation seed: every method and training seed meets the same evaluation conditions
EVAL_SEED = 0

#: budget fields that only say how a job evaluates: the jobs of one task may differ in them
EVALUATION_FIELDS = ("n_eval", "eval_fractions")
#: budget fields that do not change how one seed's model trains (the seed count of a protocol, too)
NOT_TRAINING = (*EVALUATION_FIELDS, "n_seeds")

_DATASETS: dict[str, tuple[Env, Dataset, Dataset | None]] = {}


def env_and_data(env_name: str) -> tuple[Env, Dataset, Dataset | None]:
    """The env, its demonstrations and its held-out validation demonstrations, built once per process."""
    if env_name not in _DATASETS:
        env = ENVS.get(env_name)()
        _DATASETS[env_name] = (env, env.demonstrations(), env.validation())
    return _DATASETS[env_name]


def budget_subset(data: Dataset, budget: Any) -> Dataset:
    """The part of ``data`` a job under ``budget`` uses: its fixed-seed cap (``max_train_examples``) of it.
    The training set's fingerprint is the run's ``dataset_fingerprint``."""
    return data.subset(budget.max_train_examples, seed=0)


class BoundPolicy(Policy):
    """A trained method with the job's sampler options fixed: the ``harness.api.Policy`` an env scores."""

    def __init__(self, method: Any, sampler: dict[str, Any]) -> None:
        self.method = method
        self.sampler = sampler

    @property
    def options(self) -> dict[str, Any]:
        return dataclasses.asdict(self.method.sampler_options(self.sampler))

    def sample(self, obs: np.ndarray, n: int = 1, seed: int | None = None) -> np.ndarray:
        return self.method.sample(obs, n=n, seed=seed, sampler=self.sampler)

    @property
    def energy(self) -> EnergyFn | None:
        return self.method.energy if isinstance(self.method, EnergyModel) else None


def trainer_name(job: JobSpec) -> str:
    """The method whose training a job uses (diffusion_x -> diffusion_bc; most methods: their own)."""
    return METHODS.get(job.method).trains_as or job.method


def train_key(job: JobSpec) -> tuple:
    """Jobs with the same key share one trained model (sampling variants, CFG weights; the jobs of a suite
    that ``trains_with`` another and that suite's)."""
    # what a variant evaluates (its sample count, its learning-curve points) is not part of the training
    training_budget = {k: v for k, v in job.budget_config.items() if k not in NOT_TRAINING}
    suite = _suite(job)
    trains_in = (suite.trains_with or job.suite) if suite else job.suite
    return (trains_in, job.env, trainer_name(job), job.arch, job.seed, job.budget,
            stable_hash([job.method_config, training_budget, job.encoder, job.encoder_weights]))


def _suite(job: JobSpec) -> Any:
    """The job's registered suite (None for a job made outside the registry, as some tests do)."""
    return SUITES.get(job.suite) if job.suite in SUITES else None


@dataclasses.dataclass(frozen=True)
class TrainedModel:
    """A task's model as a FINISHED job stored it (its checkpoint, that job's method, id and run): loaded
    instead of trained."""

    path: Path
    method: str
    job_id: str
    run_id: str


@dataclasses.dataclass
class _Task:
    """What a task's jobs are evaluated with: the model (trained or loaded), its env and data, its training
    summaries and its resume file (None for a loaded model)."""

    model: Any
    env: Env
    data: Dataset
    validation: Dataset | None
    fit_metrics: dict[str, float]
    resume: ResumeFile | None


def run_task(jobs: list[JobSpec], staging_root: Path,
             progress: Callable[[int, int, float], None] | None = None, device: str = "cpu",
             trained: TrainedModel | None = None) -> list[JobRecord]:
    """Train once (or load ``trained``, a finished sibling's model), evaluate every job (sampling variant) of
    the task; artifacts go to ``staging_root/<job id>``.

    Never raises: a failure becomes a FAILED record for each job it stopped.
    """
    t0 = time.perf_counter()
    start_ms = int(time.time() * 1000)  # the run's start time in the store: its task's start
    first = jobs[0]
    # a job this task evaluated before its process died (sealed, its record beside it) is not evaluated again
    # when the model it was evaluated with is, to the byte, the one this task trains again (or resumes)
    done = {job.id: rec for job in jobs if (rec := sealed_record(staging_root, job)) is not None}
    stage = _stage(jobs, staging_root, done)
    tags = {"arch": first.arch, "seed": str(first.seed), "budget": first.budget, "env": first.env,
            "trained_with": first.id, "device": device, "eval_seed": str(EVAL_SEED)}
    series: dict[str, dict[str, list[tuple[int, float]]]] = {job.id: {} for job in jobs}
    try:
        task = _train_or_load(jobs, staging_root, tags, series, progress, device, trained, t0)
    except Exception as e:  # noqa: BLE001  (a failing job is recorded, not raised)
        return [_failed(job, e, stage[job.id], tags, t0, start_ms) for job in jobs]
    timed = suite.time_actions if (suite := _suite(first)) else 0
    records = {job.id: _evaluate(job, task, stage[job.id], done.get(job.id), tags, series[job.id], timed,
                                 start_ms) for job in jobs}
    if task.resume is not None and all(r.status == "FINISHED" for r in records.values()):
        task.resume.remove()
    return [records[job.id] for job in jobs]


def _stage(jobs: list[JobSpec], staging_root: Path, done: dict[str, JobRecord]) -> dict[str, Path]:
    """Each job's empty staging directory, written under a temporary name and moved to ``<job id>`` once
    complete, so nothing reads a half-written one (a sealed one of ``done`` is kept)."""
    stage = {}
    for job in jobs:
        stage[job.id] = staging_root / f"{job.id}{PARTIAL}"
        for old in (stage[job.id], *(() if job.id in done else (staging_root / job.id,))):
            shutil.rmtree(old, ignore_errors=True)
        stage[job.id].mkdir(parents=True)
    return stage


def _train_or_load(jobs: list[JobSpec], staging_root: Path, tags: dict[str, str],
                   series: dict[str, dict[str, list[tuple[int, float]]]],
                   progress: Callable[[int, int, float], None] | None, device: str,
                   trained: TrainedModel | None, t0: float) -> _Task:
    """The task's data (its tags added to ``tags``) and its model: trained under the first job's budget,
    stopping at every learning-curve point any job asks for, or loaded from ``trained``."""
    first = jobs[0]
    fractions = sorted({float(f) for job in jobs for f in job.budget_config.get("eval_fractions", ())})
    budget = dataclasses.replace(budget_of(first.budget_config), eval_fractions=tuple(fractions))
    env, data, validation = env_and_data(first.env)
    tags["eval_protocol"] = env.eval_protocol(first.options)
    train = budget_subset(data, budget)
    if validation is not None:  # a budget that caps the training set caps the held-out one too
        validation = budget_subset(validation, budget)
    tags.update({"dataset": data.name, "dataset_fingerprint": train.fingerprint, "n_train": str(len(train))})
    tags["device"] = describe_device(device)
    tags.update(compute_tags())
    if trained is not None:
        # a stored model has no learning curve to add to: the task's jobs are evaluated at the end only
        model = METHODS.get(trained.method).load(trained.path, device)
        tags.update({"trained_with": trained.job_id, "model_from_run": trained.run_id})
        fit_metrics = {"train/task_seconds": time.perf_counter() - t0, "train/reused_model": 1.0}
        return _Task(model, env, data, validation, fit_metrics, None)
    model = build_model(first, env, device)
    curves = _Curves(jobs, model, env, series, min(budget.batch_size, len(train)), progress)
    resume = ResumeFile(resume_path(staging_root, first), extra=series)
    fit = model.fit(train, budget, curves.progress, curves.evaluate, validation, curves.validation, resume)
    fit_metrics = {**fit, "train/task_seconds": time.perf_counter() - t0}
    if resume.resumed_step:
        fit_metrics["train/resumed_at_step"] = float(resume.resumed_step)
    return _Task(model, env, data, validation, fit_metrics, resume)


def build_model(job: JobSpec, env: Env, device: str = "cpu") -> Any:
    """The untrained model of ``job``'s task: its trainer with the job's config, architecture and seed."""
    trainer = METHODS.get(trainer_name(job))
    cfg = trainer.Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in job.method_config.items()})
    return trainer(cfg, env.obs_shape, env.action_dim, job.arch, seed=job.seed, encoder=job.encoder,
                   encoder_weights=job.encoder_weights, device=device, action_kinds=env.action_kinds,
                   action_box=(env.action_low, env.action_high))


def _evaluate(job: JobSpec, task: _Task, stage: Path, done: JobRecord | None, tags: dict[str, str],
              series: dict[str, list[tuple[int, float]]], timed: int, start_ms: int) -> JobRecord:
    """One job of the task evaluated (or its sealed record taken, where its model is the same to the byte)
    and its record sealed; a failure is a FAILED record."""
    t_job = time.perf_counter()
    try:
        method = task.model.as_variant(METHODS.get(job.method))
        method.save(stage / "model.pt")
        if done is not None:
            if _same_file(done.artifact_dir / "model.pt", stage / "model.pt"):
                shutil.rmtree(stage, ignore_errors=True)
                return done
            shutil.rmtree(done.artifact_dir, ignore_errors=True)  # evaluated with another model: again
        n_eval = job.budget_config["n_eval"]  # a variant may evaluate on fewer samples than its task
        policy = BoundPolicy(method, dict(job.sampler))
        metrics = task.env.evaluate(policy, n_eval, EVAL_SEED, stage, job.options)
        if timed:
            held_out = task.data if task.validation is None else task.validation
            metrics.update(time_sampling(policy, held_out.obs, timed, EVAL_SEED, stage))
        metrics.update(task.fit_metrics)
        metrics["eval/seconds"] = time.perf_counter() - t_job
        metrics["job/seconds"] = task.fit_metrics["train/task_seconds"] + metrics["eval/seconds"]
        bad = [k for k, v in metrics.items() if not np.isfinite(v)]
        if bad:
            raise FloatingPointError(f"non-finite metric(s): {', '.join(bad)}")
        (stage / "summary.json").write_text(json.dumps({"job_id": job.id, "metrics": metrics}, indent=1))
        rec = JobRecord(job.id, job.suite, "FINISHED", job.resolved(), metrics, {**tags, **job_tags(job)},
                        None, series, start_ms, int(time.time() * 1000))
        _write_record(stage, rec)
        return dataclasses.replace(rec, artifact_dir=_seal(stage))
    except Exception as e:  # noqa: BLE001  (a failing job is recorded, not raised)
        return _failed(job, e, stage, tags, t_job, start_ms)


#: a FINISHED job's record, written into its staging directory before the directory is sealed
RECORD = "record.json"


def _same_file(a: Path, b: Path) -> bool:
    try:
        return filecmp.cmp(a, b, shallow=False)
    except OSError:  # the sealed one is missing
        return False


def _write_record(stage: Path, rec: JobRecord) -> None:
    fields = {"job_id": rec.job_id, "params": rec.params, "metrics": rec.metrics, "tags": rec.tags,
              "series": rec.series, "start_ms": rec.start_ms, "end_ms": rec.end_ms}
    (stage / RECORD).write_text(json.dumps(fields, indent=1))


def sealed_record(staging_root: Path, job: JobSpec) -> JobRecord | None:
    """The FINISHED record of ``job`` left sealed in ``staging_root`` by a task whose process died before the
    grid logged it (the other jobs of a task are evaluated after it, so a long one can outlive a session):
    its job id and resolved config are this job's; tagged ``evaluation_from_staging``. ``run_task`` uses it
    only when the sealed ``model.pt`` is byte-identical to the model it trains (or resumes) again."""
    path = staging_root / job.id / RECORD
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if saved.get("job_id") != job.id or saved.get("params") != json.loads(json.dumps(job.resolved())):
        return None
    series = {k: [tuple(p) for p in v] for k, v in saved["series"].items()}
    return JobRecord(job.id, job.suite, "FINISHED", job.resolved(), saved["metrics"],
                     {**saved["tags"], "evaluation_from_staging": "true"}, path.parent, series,
                     saved["start_ms"], saved["end_ms"])


#: suffix of a job's staging directory while it is being written
PARTIAL = ".partial"


def _seal(partial: Path) -> Path:
    """Move a complete staging directory to its final name (its job id)."""
    final = partial.with_name(partial.name.removesuffix(PARTIAL))
    shutil.rmtree(final, ignore_errors=True)
    partial.rename(final)
    return final


def resume_path(staging_root: Path, job: JobSpec) -> Path:
    """The resume file of the training of the task ``job`` leads: kept beside the staging directories
    until the task's jobs all finish, so a grid killed mid-training goes on from it when run again."""
    return staging_root / RESUME_DIR / f"{job.id}.pt"


class _Curves:
    """Learning curves of a task: the smoothed training loss about 200 times, and every job's metrics at
    the budget's ``eval_fractions`` (each sampling variant of the model evaluated as at the end, at the
    fractions of its own budget: a costly variant may have none), keyed by training samples seen."""

    def __init__(self, jobs: list[JobSpec], model: Any, env: Env, series: dict[str, dict[str, list]],
                 batch: int, progress: Callable[[int, int, float], None] | None) -> None:
        self.jobs, self.model, self.env, self.series, self.batch, self.bar = (jobs, model, env, series, batch,
                                                                              progress)

    def progress(self, step: int, total: int, loss: float) -> None:
        if step % max(1, total // 200) == 0 or step == total:
            for job in self.jobs:
                self.series[job.id].setdefault("train/loss", []).append((step * self.batch, float(loss)))
        if self.bar is not None:
            self.bar(step, total, loss)

    def validation(self, samples: int, loss: float) -> None:
        for job in self.jobs:
            self.series[job.id].setdefault("val_loss", []).append((samples, float(loss)))

    def evaluate(self, fraction: float, samples: int) -> None:
        for job in self.jobs:
            if not any(abs(float(f) - fraction) < 1e-12 for f in job.budget_config.get("eval_fractions", ())):
                continue
            method = self.model.as_variant(METHODS.get(job.method))
            with tempfile.TemporaryDirectory(prefix="harness-curve-") as tmp:
                metrics = self.env.evaluate_curve(BoundPolicy(method, dict(job.sampler)),
                                                  job.budget_config["n_eval"], EVAL_SEED, Path(tmp),
                                                  job.options)
            for key, value in metrics.items():
                self.series[job.id].setdefault(key, []).append((samples, float(value)))


def job_tags(job: JobSpec) -> dict[str, str]:
    """The tags that name a job's grid cell beside its task's (what reports group by)."""
    return {"method": job.method, "sampler": json.dumps(dict(job.sampler))}


def _failed(job: JobSpec, e: Exception, staging: Path, tags: dict[str, str], t0: float,
            start_ms: int) -> JobRecord:
    reason = f"{type(e).__name__}: {e}"
    (staging / "traceback.txt").write_text(traceback.format_exc())
    return JobRecord(job.id, job.suite, "FAILED", job.resolved(), {"job/seconds": time.perf_counter() - t0},
                     {**tags, **job_tags(job), "failure_reason": reason[:5000]}, _seal(staging),
                     start_ms=start_ms, end_ms=int(time.time() * 1000))

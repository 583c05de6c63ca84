"""One job: load data, fit under the budget, evaluate, and hand back a record.

Runs inside a worker process (or in-process with one worker). It never raises for a
failing job: the failure becomes a FAILED record with its reason, so the grid goes on.
"""

from __future__ import annotations

import json
import shutil
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from harness.api import Dataset, Env
from harness.registry import ENVS, METHODS
from harness.specs import Budget, JobSpec
from harness.tracking import JobRecord

#: fixed evaluation seed: every method and training seed meets the same evaluation conditions
EVAL_SEED = 0

_DATASETS: dict[str, tuple[Env, Dataset]] = {}


def env_and_data(env_name: str) -> tuple[Env, Dataset]:
    """The env and its demonstrations, built once per process."""
    if env_name not in _DATASETS:
        env = ENVS.get(env_name)()
        _DATASETS[env_name] = (env, env.demonstrations())
    return _DATASETS[env_name]


class BoundPolicy:
    """A trained method with the job's sampler options fixed."""

    def __init__(self, method: Any, sampler: dict[str, Any]) -> None:
        self.method = method
        self.sampler = sampler

    def sample(self, obs: np.ndarray, n: int = 1, seed: int | None = None) -> np.ndarray:
        return self.method.sample(obs, n=n, seed=seed, sampler=self.sampler)


def run_job(job: JobSpec, staging_root: Path, progress: Callable[[int, int, float], None] | None = None
            ) -> JobRecord:
    """Train and evaluate one job; artifacts go to ``staging_root/<job id>``."""
    t0 = time.perf_counter()
    staging = staging_root / job.id
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    tags = {"method": job.method, "arch": job.arch, "seed": str(job.seed), "budget": job.budget,
            "env": job.env, "sampler": json.dumps(dict(job.sampler))}
    params = job.resolved()
    try:
        budget = Budget(**job.budget_config)
        env, data = env_and_data(job.env)
        train = data.subset(budget.max_train_examples, seed=0)
        tags.update({"dataset": data.name, "dataset_fingerprint": train.fingerprint,
                     "n_train": str(len(train))})
        cls = METHODS.get(job.method)
        cfg = cls.Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in job.method_config.items()})
        method = cls(cfg, env.obs_shape, env.action_dim, job.arch, seed=job.seed)
        fit_metrics = method.fit(train, budget, progress)
        method.save(staging / "model.pt")
        t_eval = time.perf_counter()
        metrics = env.evaluate(BoundPolicy(method, dict(job.sampler)), budget.n_eval, EVAL_SEED, staging)
        metrics.update(fit_metrics)
        metrics["eval/seconds"] = time.perf_counter() - t_eval
        metrics["job/seconds"] = time.perf_counter() - t0
        bad = [k for k, v in metrics.items() if not np.isfinite(v)]
        if bad:
            raise FloatingPointError(f"non-finite metric(s): {', '.join(bad)}")
        (staging / "summary.json").write_text(json.dumps({"job_id": job.id, "metrics": metrics}, indent=1))
        return JobRecord(job.id, job.suite, "FINISHED", params, metrics, tags, staging)
    except Exception as e:  # noqa: BLE001  (a failing job is recorded, not raised)
        reason = f"{type(e).__name__}: {e}"
        tags["failure_reason"] = reason[:5000]
        (staging / "traceback.txt").write_text(traceback.format_exc())
        return JobRecord(job.id, job.suite, "FAILED", params, {"job/seconds": time.perf_counter() - t0},
                         tags, staging)

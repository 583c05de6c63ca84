"""``harness rescore``: compute a metric again from what finished runs stored, and log it to them.

A metric made exact after runs were scored is recomputed from each run's stored artifact by its env
(``Env.rescore``; what it can recompute, from which artifact, is the env's ``Env.rescorable``), never from a
formula: the new values are logged to the same run (its value before
is kept as ``<metric>_before_rescore``, and the tag ``rescored`` says when and what), so a table built
afterwards names the same runs. Until every run of a suite's budget is rescored, its tables show the rescored
runs' values before (``one_protocol``): a column never mixes protocols. Runs already exact are skipped unless
forced. Each run is logged as soon as it is done, so an interrupted rescore keeps what it finished;
``workers`` > 1 scores that many runs at once in spawned processes (the store is written by this process
only), splitting the CPU's threads between them.
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path

from harness.api import Rescorable
from harness.device import worker_threads
from harness.registry import ENVS, SUITES
from harness.tracking import RunRecord, Tracker

#: a rescored run keeps each value it had before as ``<metric>_before_rescore``
BEFORE = "_before_rescore"


class RescoreError(ValueError):
    """A suite whose env has nothing to rescore."""


@dataclass
class RescoreSummary:
    rescored: int = 0
    skipped: int = 0
    missing: list[str] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)


def rescore_runs(tracker: Tracker, suite: str, budget: str | None = None, force: bool = False,
                 echo: Callable[[str], None] = print, workers: int = 1) -> RescoreSummary:
    """Rescore the suite's FINISHED runs (of ``budget``) from the artifact its env's ``rescorable`` names."""
    env = SUITES.get(suite).env
    spec = ENVS.get(env).rescorable
    if spec is None:
        raise RescoreError(f"suite {suite}: its env {env} has nothing to rescore (no Env.rescorable); "
                           f"envs that do: {', '.join(n for n, e in ENVS.items() if e.rescorable) or 'none'}")
    out = RescoreSummary()
    runs = [r for r in tracker.runs(suite) if budget is None or r.tags.get("budget") == budget]
    todo = [r for r in runs if force or r.metrics.get(spec.exact_flag) != 1.0]
    out.skipped = len(runs) - len(todo)
    stored = []
    for run in todo:
        if tracker.has_artifact(run.run_id, spec.artifact):
            stored.append(run)
        else:
            out.missing.append(run.tags.get("job_id", run.run_id))

    def log(run, new: dict[str, float], seconds: float) -> None:
        before = {f"{k}{BEFORE}": run.metrics[k] for k in new if k in run.metrics
                  and not k.startswith("metrics/") and k != spec.exact_flag and run.metrics[k] != new[k]}
        tracker.log_metrics(run.run_id, {**new, **before})
        tracker.set_tag(run.run_id, "rescored", f"{time.strftime('%Y-%m-%d')}: {', '.join(sorted(new))}")
        if run.tags.get("eval_protocol"):
            tracker.set_tag(run.run_id, f"eval_protocol{BEFORE}", run.tags["eval_protocol"])
        tracker.set_tag(run.run_id, "eval_protocol", ENVS.get(run.tags["env"])().rescored_protocol())
        out.rescored += 1
        out.seconds.append(seconds)
        shown = ", ".join(f"{k} {v:.6g}" for k, v in new.items() if not k.startswith("metrics/"))
        echo(f"[{out.rescored}/{len(stored)}] {run.tags.get('job_id', run.run_id)}: {shown} "
             f"({seconds:.0f} s)")

    with tempfile.TemporaryDirectory(prefix="harness-rescore-") as tmp:
        def fetch(run) -> Path:
            folder = Path(tmp) / run.run_id
            folder.mkdir()
            tracker.download(run.run_id, spec.artifact, folder)
            return folder

        if workers <= 1:
            for run in stored:
                new, seconds = _score(run.tags["env"], fetch(run), run.tags.get("dataset_fingerprint", ""))
                log(run, new, seconds)
            return out
        threads = max(1, (os.cpu_count() or 1) // workers)
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=worker_threads, initargs=(threads,)) as pool:
            queue, running = list(stored), {}
            while queue or running:
                # fetch each run's artifact only when a worker is free
                while queue and len(running) < workers:
                    run = queue.pop(0)
                    running[pool.submit(_score, run.tags["env"], fetch(run),
                                        run.tags.get("dataset_fingerprint", ""))] = run
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    log(running.pop(future), *future.result())
    return out


def rescorable_of(env: str) -> Rescorable | None:
    """The ``Env.rescorable`` of a registered env (None for an env that is not registered here)."""
    return ENVS.get(env).rescorable if env in ENVS else None


def one_protocol(runs: list[RunRecord], spec: Rescorable | None) -> list[RunRecord]:
    """``runs`` (one table's) as the table shows them: where some are exact and others are not exact yet, the
    exact ones carry their values by the earlier protocol again, so that no column mixes the exact protocol
    with it: a rescored run its values before the rescore (``<metric>_before_rescore``, and the evaluation
    protocol tag it had, or none where it recorded none; the tag ``rescored`` stays), a run scored exactly at
    birth the values its evaluation also computed by the earlier protocol (``<metric>_subsample``; its
    ``eval_protocol`` tag, which names the exact one, is left out); once all are exact, as they are. An exact
    run with neither is shown as it is. ``spec``: the runs' env's ``rescorable`` (None: nothing to rescore,
    the runs as they are)."""
    if spec is None or all(r.metrics.get(spec.exact_flag) == 1.0 for r in runs):
        return runs
    out = []
    for r in runs:
        if r.metrics.get(spec.exact_flag) == 1.0:
            suffix = BEFORE if "rescored" in r.tags else spec.earlier_suffix
            earlier = {k[: -len(suffix)]: v for k, v in r.metrics.items() if k.endswith(suffix)}
            if earlier:
                tags = {k: v for k, v in r.tags.items() if k != "eval_protocol"}
                if suffix == BEFORE and r.tags.get(f"eval_protocol{BEFORE}"):
                    tags["eval_protocol"] = r.tags[f"eval_protocol{BEFORE}"]
                r = replace(r, metrics={**r.metrics, **earlier, spec.exact_flag: 0.0}, tags=tags)
        out.append(r)
    return out


def _score(env_name: str, folder: Path, fingerprint: str) -> tuple[dict[str, float], float]:
    """One run's new metrics from its rollouts in ``folder`` (in a worker process or this one), and the
    seconds."""
    t0 = time.perf_counter()
    new = ENVS.get(env_name)().rescore(folder, fingerprint)
    return new, time.perf_counter() - t0

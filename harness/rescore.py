"""``harness rescore``: compute a metric again from what finished runs stored, and log it to them.

A metric made exact after runs were scored (the kitchen's state Wasserstein: the subsample protocol
before, exact at the full size now) is recomputed from each run's stored rollouts by its env
(``Env.rescore``), never from a formula: the new values are logged to the same run (its value before
is kept as ``<metric>_before_rescore``, and the tag ``rescored`` says when and what), so a table built
afterwards names the same runs. Runs already exact are skipped unless forced.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from harness.registry import ENVS
from harness.tracking import Tracker

#: the flag an env's rescored metrics carry: a run with it set is skipped
EXACT_FLAG = "state_wasserstein_exact"
STORED = "rollouts.npz"


@dataclass
class RescoreSummary:
    rescored: int = 0
    skipped: int = 0
    missing: list[str] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)


def rescore_runs(tracker: Tracker, suite: str, budget: str | None = None, force: bool = False,
                 echo: Callable[[str], None] = print) -> RescoreSummary:
    """Rescore the suite's FINISHED runs (of ``budget``) from their stored ``rollouts.npz``."""
    out = RescoreSummary()
    runs = [r for r in tracker.runs(suite) if budget is None or r.tags.get("budget") == budget]
    todo = [r for r in runs if force or r.metrics.get(EXACT_FLAG) != 1.0]
    out.skipped = len(runs) - len(todo)
    for i, run in enumerate(todo, 1):
        if not tracker.has_artifact(run.run_id, STORED):
            out.missing.append(run.tags.get("job_id", run.run_id))
            continue
        env = ENVS.get(run.tags["env"])()
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="harness-rescore-") as tmp:
            tracker.download(run.run_id, STORED, Path(tmp))
            new = env.rescore(Path(tmp), run.tags.get("dataset_fingerprint", ""))
        before = {f"{k}_before_rescore": run.metrics[k] for k in new if k in run.metrics
                  and not k.startswith("metrics/") and k != EXACT_FLAG and run.metrics[k] != new[k]}
        tracker.log_metrics(run.run_id, {**new, **before})
        tracker.set_tag(run.run_id, "rescored", f"{time.strftime('%Y-%m-%d')}: {', '.join(sorted(new))}")
        tracker.set_tag(run.run_id, "eval_protocol", env.rescored_protocol())
        out.rescored += 1
        out.seconds.append(time.perf_counter() - t0)
        shown = ", ".join(f"{k} {v:.6g}" for k, v in new.items() if not k.startswith("metrics/"))
        echo(f"[{i}/{len(todo)}] {run.tags.get('job_id', run.run_id)}: {shown} ({out.seconds[-1]:.0f} s)")
    return out

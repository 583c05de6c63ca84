"""Executor scaling: one fixed grid's wall time with the local executor at 1 worker on 1 core (``taskset``:
one torch thread), 1 worker on every core (its torch threads), 2 workers, and with Ray on 2 CPUs (a local
instance the grid starts, its start-up included), one after the other, each in a fresh store.

The grid: the whole claw grid at the smoke budget with 6 seeds (108 jobs, 66 trainings of every method): short
jobs, so the executor's own costs (starting workers and Ray, shipping tasks and artifacts, logging) weigh in
as they would on a cluster's many small jobs. Measure on a quiet machine: a grid beside other work measures
the other work. The summary prints each wall time and its speed-up over one worker on one core; the figure
goes to ``results/benchmarks/executor_scaling.png``.

    .venv/bin/python -m pytest benchmarks/test_executor_scaling.py --benchmark-only -m ''
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GRID = ("run", "--suite", "claw", "--budget", "smoke", "--seeds", "6")
JOBS = 108
#: (command prefix, harness run options) of each case
CASES = {"local-1": (("taskset", "-c", "0"), ("--workers", "1")),
         "local-1-all-cores": ((), ("--workers", "1")), "local-2": ((), ("--workers", "2")),
         "ray-2": ((), ("--executor", "ray"))}
WALL: dict[str, float] = {}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_grid_wall_time(benchmark, case, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0", "MPLBACKEND": "Agg"}
    env.pop("MLFLOW_TRACKING_URI", None)

    def run() -> None:
        t0 = time.perf_counter()
        prefix, options = CASES[case]
        r = subprocess.run([*prefix, sys.executable, "-m", "harness.cli", *GRID, *options], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=3600, check=False)
        WALL[case] = time.perf_counter() - t0
        assert r.returncode == 0 and f"{JOBS} finished, 0 failed" in r.stdout, r.stderr[-3000:]

    benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update({"case": case, "wall_s": WALL[case]})
    if len(WALL) == len(CASES):  # the last case: the figure of all three
        _figure()


def _figure() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.report.figures import savefig

    base = WALL["local-1"]
    fig, ax = plt.subplots(figsize=(5, 3))
    names = list(CASES)
    ax.bar(names, [base / WALL[n] for n in names], color=["#999999", "#bbbbbb", "#4477aa", "#ee6677"])
    ax.axhline(1.8, ls="--", lw=1, color="k")
    for x, n in enumerate(names):
        ax.text(x, base / WALL[n], f"{WALL[n]:.0f} s", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("speed-up over local-1 (1 core)")
    ax.set_title(f"claw smoke grid, 6 seeds: {JOBS} jobs", fontsize=9)
    out = ROOT / "results" / "benchmarks" / "executor_scaling.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    savefig(fig, out, dpi=150)
    plt.close(fig)

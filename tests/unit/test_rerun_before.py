"""``--rerun-before T``: a rerun that goes on where it stopped. Jobs with a FINISHED run started at T or later
are done; a resume file or sealed evaluation written since T is this rerun's own and is gone on from, one
written before T is an older grid's and is removed."""

import os
import time

from harness.cli import main
from harness.executor import run_grid
from harness.job import resume_path, run_task
from harness.tracking import Tracker
from tests.unit.test_learning_curves import gridworld_jobs
from tests.unit.test_resume import kill_at


def now_ms() -> int:
    time.sleep(0.01)  # store times are in ms: T lies strictly between what ran before and after it
    return int(time.time() * 1000)


def test_a_rerun_before_a_time_goes_on_where_it_stopped(workdir, monkeypatch):
    monkeypatch.setenv("HARNESS_RESUME_EVERY_S", "0")
    jobs = gridworld_jobs((0.25, 0.5))
    tracker = Tracker("sqlite:///" + str(workdir / "mlflow.db"))
    stage = workdir / "staging"
    assert run_grid(jobs, tracker, workers=1, staging_root=stage).finished == 2
    first = {r.tags["job_id"]: r for r in tracker.runs("gridworld-cfg")}

    # a resume file an older grid left (before T): removed, so the rerun trains from the start
    run_task(jobs, stage, progress=kill_at(30))
    old = time.time() - 60
    os.utime(resume_path(stage, jobs[0]), (old, old))
    t = now_ms()
    assert run_grid(jobs, tracker, workers=1, staging_root=stage, rerun_before=t).finished == 2
    redone = {r.tags["job_id"]: r for r in tracker.runs("gridworld-cfg")}
    assert all(redone[j.id].run_id != first[j.id].run_id for j in jobs)
    assert not any("train/resumed_at_step" in r.metrics for r in redone.values())
    # the same models, the same scores (deterministic), and nothing left to do before the same time
    assert all(redone[j.id].metrics["learnt_p_right_o1"] == first[j.id].metrics["learnt_p_right_o1"]
               for j in jobs)
    assert run_grid(jobs, tracker, workers=1, staging_root=stage, rerun_before=t).finished == 0

    # a rerun from T2 stopped part way (its resume file is written after T2): started again, it goes on from
    # it
    t2 = now_ms()
    run_task(jobs, stage, progress=kill_at(30))
    again = run_grid(jobs, tracker, workers=1, staging_root=stage, rerun_before=t2)
    assert again.finished == 2
    latest = {r.tags["job_id"]: r for r in tracker.runs("gridworld-cfg")}
    assert all(latest[j.id].metrics["train/resumed_at_step"] > 20 for j in jobs)
    assert all(latest[j.id].metrics["learnt_p_right_o1"] == first[j.id].metrics["learnt_p_right_o1"]
               for j in jobs)
    assert not resume_path(stage, jobs[0]).exists()


def test_rerun_before_takes_an_iso_time_and_not_with_rerun(workdir, capsys):
    grid = ["run", "--suite", "claw", "--budget", "smoke", "--dry-run"]
    assert main([*grid, "--rerun-before", "yesterday"]) == 2
    assert "--rerun-before: 'yesterday' is not an ISO 8601 time" in capsys.readouterr().err
    assert main([*grid, "--rerun-before", "2026-12-18T02:45", "--rerun"]) == 2
    assert "--rerun and --rerun-before: give one" in capsys.readouterr().err
    assert main([*grid, "--rerun-before", "9999-01-01T00:00"]) == 2  # nothing would ever be done
    assert "--rerun-before: '9999-01-01T00:00' is in the future" in capsys.readouterr().err
    assert main([*grid, "--rerun-before", "2026-01-01T00:00+01:00"]) == 0

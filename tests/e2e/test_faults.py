"""Faults injected for real into grids of the local executor: a worker SIGKILLed in a job, the grid's own
process SIGKILLed, two grids on one store at once, an artifact directory that cannot be written, NaN losses.
Whatever happens, no job id ends with two FINISHED runs, and no FINISHED run lacks its artifacts."""

from __future__ import annotations

import signal
from pathlib import Path
from urllib.parse import urlparse

import pytest

from harness.tracking import Tracker
from tests.faults import environment, harness, make_site, results, start_harness, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ci]  # CI runs it after the default suite



@pytest.fixture()
def grid(tmp_path):
    """(cwd, env, store uri) of a fresh working directory with the fault plug-in installed."""
    site = make_site(tmp_path / "site")
    faults = tmp_path / "faults"
    faults.mkdir()
    cwd = tmp_path / "work"
    cwd.mkdir()
    return cwd, environment(site, cwd, faults), "sqlite:///" + str(cwd / "results" / "mlflow.db")


def by_status(uri: str, status: str) -> dict[str, list]:
    out: dict[str, list] = {}
    for run in Tracker(uri).runs("faults", status=status, superseded=True):  # a --rerun job: every run
        out.setdefault(run.tags["job_id"], []).append(run)
    return out


def artifacts_of(run) -> set[str]:
    root = Path(urlparse(run.artifact_uri).path)
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_a_killed_worker_is_retried_once_then_failed_with_the_reason_and_the_others_finish(grid):
    cwd, env, uri = grid
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--workers", "2",
                "--methods", "mse,kill_once,kill_always,nan_loss", cwd=cwd, env=env)
    assert r.returncode == 4, r.stderr[-3000:]  # the exit status counts the failed jobs
    assert "4 finished, 4 failed" in r.stdout
    finished, failed = by_status(uri, "FINISHED"), by_status(uri, "FAILED")
    assert sorted(j.split("__")[2] for j in finished) == ["kill_once"] * 2 + ["mse"] * 2
    assert all(len(runs) == 1 for runs in finished.values())
    assert sorted(j.split("__")[2] for j in failed) == ["kill_always"] * 2 + ["nan_loss"] * 2
    faults = Path(env["HARNESS_FAULTS_DIR"])
    # each seed of kill_once was killed once and ran again; kill_always twice, then FAILED
    for seed in (0, 1):
        assert len(list(faults.glob(f"KillOnce-s{seed}-*"))) == 1
        assert len(list(faults.glob(f"KillAlways-s{seed}-*"))) == 2
    for job_id, runs in failed.items():
        reason = runs[0].tags["failure_reason"]
        if "kill_always" in job_id:
            assert reason == "worker process died (killed by SIGKILL), on each of its 2 attempts"
        else:
            assert reason.startswith("NonFiniteLoss: non-finite training loss nan")
    assert r.stderr.count("retrying ") == 4
    for runs in finished.values():
        assert {"model.pt", "summary.json"} <= artifacts_of(runs[0])


def test_the_grid_killed_with_sigkill_completes_when_run_again_with_one_finished_run_per_job(grid):
    cwd, env, uri = grid
    args = ("run", "--suite", "faults", "--budget", "smoke", "--workers", "2", "--methods", "mse,slow")
    proc = start_harness(*args, cwd=cwd, env=env)
    try:
        wait_until(lambda: (cwd / "results" / "mlflow.db").exists() and by_status(uri, "FINISHED"), 300,
                   "a first finished run")
        workers = [pid for pid in _children_of(proc.pid) if "spawn_main" in _cmdline(pid)]
    finally:
        proc.send_signal(signal.SIGKILL)  # the grid's own process, as the OOM killer would
        proc.communicate(timeout=60)
    before = by_status(uri, "FINISHED")
    assert 1 <= len(before) < 4, "the kill was meant to land mid-grid"
    # its workers died with it (they would otherwise train on into the staging directory of the next run)
    assert workers
    wait_until(lambda: not any(_alive(pid) for pid in workers), 30, "the workers' end")
    r = harness(*args, cwd=cwd, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"{len(before)} done, {4 - len(before)} to run" in r.stdout
    finished = by_status(uri, "FINISHED")
    assert len(finished) == 4 and all(len(runs) == 1 for runs in finished.values())
    assert {k: runs[0].run_id for k, runs in before.items()} == {k: finished[k][0].run_id for k in before}
    for runs in finished.values():  # a run is FINISHED only with all its artifacts stored
        assert {"model.pt", "summary.json"} <= artifacts_of(runs[0])
    assert not Tracker(uri).runs("faults", status="RUNNING")  # a run cut off mid-logging was ended FAILED
    assert not (cwd / "results" / "staging").exists() or not any(
        p.name.endswith(".partial") for p in (cwd / "results" / "staging").iterdir())


def _children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return ""


def test_two_grids_on_one_store_at_once_train_each_job_once(grid):
    cwd, env, uri = grid
    args = ("run", "--suite", "faults", "--budget", "smoke", "--workers", "1", "--methods", "mse,slow")
    procs = [start_harness(*args, cwd=cwd, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-3000:] for _, err in outs]
    assert not any("database is locked" in err for _, err in outs)
    trained = sum(out.count("] finished ") for out, _ in outs)
    assert trained == 4, [out for out, _ in outs]  # each of the 4 jobs trained by one grid only
    finished = by_status(uri, "FINISHED")
    assert len(finished) == 4 and all(len(runs) == 1 for runs in finished.values())
    assert not by_status(uri, "FAILED")


def test_an_unwritable_artifact_directory_fails_the_job_with_one_line_naming_the_path(grid):
    cwd, env, uri = grid
    blocker = cwd / "not-a-directory"
    blocker.parent.mkdir(parents=True, exist_ok=True)
    blocker.write_text("a file where the artifact directory should be")
    Tracker(uri).client.create_experiment("faults", artifact_location=(blocker / "artifacts").as_uri())
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--workers", "1", "--methods", "mse",
                cwd=cwd, env=env)
    assert r.returncode == 2, r.stderr[-3000:]
    lines = [line for line in r.stderr.splitlines() if line.startswith("FAILED ")]
    assert (len(lines) == 2
            and all(f"cannot store the artifacts at {blocker}" in line for line in lines)), lines
    assert "Traceback" not in r.stderr
    assert not by_status(uri, "FINISHED")
    failed = by_status(uri, "FAILED")
    assert (len(failed) == 2
            and all(str(blocker) in runs[0].tags["failure_reason"] for runs in failed.values()))


def test_the_same_job_run_twice_gives_bit_identical_metrics(grid):
    cwd, env, uri = grid
    for _ in range(2):
        r = harness("run", "--suite", "faults", "--budget", "smoke", "--workers", "2", "--methods", "mse",
                    "--rerun", cwd=cwd, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
    finished = by_status(uri, "FINISHED")
    assert len(finished) == 2
    for runs in finished.values():
        first, second = (results(run.metrics) for run in runs)
        assert first == second and len(first) > 10


def test_a_run_left_running_by_a_killed_grid_is_ended_failed_by_the_next_grid(grid):
    cwd, env, uri = grid
    dry = harness("run", "--suite", "faults", "--budget", "smoke", "--methods", "mse", "--dry-run", cwd=cwd,
                  env=env)
    job_id = dry.stdout.splitlines()[0]
    tracker = Tracker(uri)
    orphan = tracker.client.create_run(tracker.experiment_id("faults"),
                                       tags={"job_id": job_id, "suite": "faults"})
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--workers", "1", "--methods", "mse",
                cwd=cwd, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    ended = tracker.client.get_run(orphan.info.run_id)
    assert ended.info.status == "FAILED" and ended.data.tags["failure_reason"].startswith("orphaned")
    assert [run.run_id for run in by_status(uri, "FINISHED")[job_id]] != [orphan.info.run_id]
    assert len(by_status(uri, "FINISHED")[job_id]) == 1


def test_a_grid_stopped_in_one_sitting_goes_on_in_another_from_its_export(grid, tmp_path):
    """The grid killed mid-training; `harness export --resume` in its folder, `harness import` in a fresh one
    (another sitting's machine: no store, no staging), and the same `harness run` there goes on from the
    carried resume file, not from step 0."""
    from harness.resume import saved_step

    cwd, env, _ = grid
    env = {**env, "HARNESS_RESUME_EVERY_S": "0"}  # a resume file after every step
    args = ("run", "--suite", "faults", "--budget", "smoke", "--methods", "slow", "--seed-ids", "0")
    resume = cwd / "results" / "staging" / "_resume"
    proc = start_harness(*args, cwd=cwd, env=env)
    try:
        wait_until(lambda: any((saved_step(f) or 0) >= 2 for f in resume.glob("*.pt")), 300,
                   "a resume file two steps on", every=0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    r = harness("export", "--to", str(tmp_path / "carried"), "--suite", "faults", "--budget", "smoke",
                "--resume", cwd=cwd, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "0 runs exported" in r.stdout and "1 resume files of trainings stopped part way" in r.stdout
    step = saved_step(next((tmp_path / "carried" / "resume").glob("*.pt")))
    assert step is not None and step >= 2

    later = tmp_path / "later"
    later.mkdir()
    r = harness("import", str(tmp_path / "carried"), cwd=later, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "1 resume files put in results/staging/_resume" in r.stdout
    r = harness(*args, cwd=later, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    [run] = Tracker("sqlite:///" + str(later / "results" / "mlflow.db")).runs("faults")
    assert run.metrics["train/resumed_at_step"] == step < run.metrics["train/steps"]

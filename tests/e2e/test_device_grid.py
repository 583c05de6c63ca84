"""scripts/device_grid.sh, the GPU machine's time-boxed calls, run on the CPU at the smoke budget: a call
leaves an export that the next call (on a bare machine) and the 2-core machine import."""

import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from harness.tracking import Tracker

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "device_grid.sh"
GRID = ("--suite", "gridworld-cfg", "--budget", "smoke", "--device", "cpu", "--workers", "1")


def call(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin", "HOME": str(cwd), "MPLBACKEND": "Agg"}
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900, check=False)


@pytest.mark.slow
@pytest.mark.ci
def test_calls_continue_from_the_last_export_and_the_runs_import_elsewhere(tmp_path):
    for machine in ("machine1", "machine2"):
        (tmp_path / machine).mkdir()
    first = call(tmp_path / "machine1", *GRID, "--out", str(tmp_path / "out1"))
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert "0 done, 5 to run" in first.stdout and "5 of 5 jobs finished" in first.stdout
    assert {p.name for p in (tmp_path / "out1").iterdir()} == {"runs.tar.gz", "staging.tar", "log.txt"}

    # a bare machine: nothing but the last call's output
    second = call(tmp_path / "machine2", *GRID, "--state", str(tmp_path / "out1"),
                  "--out", str(tmp_path / "out2"))
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert "5 done, 0 to run" in second.stdout and "5 of 5 jobs finished" in second.stdout

    with tarfile.open(tmp_path / "out2" / "runs.tar.gz") as tar:
        tar.extractall(tmp_path / "unpacked", filter="data")
    store = "sqlite:///" + str(tmp_path / "home.db")
    imported = subprocess.run([sys.executable, "-m", "harness.cli", "import", "--tracking-uri", store,
                               str(tmp_path / "unpacked" / "export")],
                              cwd=tmp_path, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)},
                              capture_output=True, text=True, check=False)
    assert imported.returncode == 0, imported.stderr[-3000:]
    runs = Tracker(store).runs("gridworld-cfg")
    assert len(runs) == 5 and {r.status for r in runs} == {"FINISHED"}


@pytest.mark.slow
@pytest.mark.ci
def test_a_call_stopped_by_its_time_box_still_leaves_its_state_and_exits_0(tmp_path):
    stopped = call(tmp_path, *GRID, "--seconds", "2", "--out", str(tmp_path / "out"))
    assert stopped.returncode == 0, stopped.stdout[-3000:] + stopped.stderr[-3000:]
    assert "exit 124" in stopped.stdout and "0 of 5 jobs finished" in stopped.stdout
    assert (tmp_path / "out" / "runs.tar.gz").is_file() and (tmp_path / "out" / "staging.tar").is_file()


def test_bad_options_are_refused_with_what_is_valid(tmp_path):
    bad = call(tmp_path, "--suite", "gridworld-cfg", "--minutes", "soon")
    assert bad.returncode == 2 and "--minutes and --seconds take whole numbers" in bad.stderr
    missing = call(tmp_path, "--budget", "smoke")
    assert missing.returncode == 2 and "--suite is required" in missing.stderr
    state = call(tmp_path, "--suite", "gridworld-cfg", "--state", str(tmp_path / "nowhere"))
    assert state.returncode == 2 and "nowhere is not a folder" in state.stderr

"""Two processes open a new SQLite store at once: both log their runs and the store opens afterwards (MLflow's
schema migration ran once, under a lock; before, both failed and left it half-migrated)."""

import subprocess
import sys
from pathlib import Path

from harness.tracking import Tracker

ROOT = Path(__file__).resolve().parents[2]
CODE = """
import sys
from harness.tracking import JobRecord, Tracker
t = Tracker(sys.argv[1])
for i in range(3):
    t.log_job(JobRecord(f"job-{sys.argv[2]}-{i}", "claw", "FINISHED", {"i": i}, {"score": float(i)}, {"seed": "0"}))
print("ok")
"""  # noqa: E501 - the child process's code, run as it is


def test_two_processes_create_and_use_one_new_store(tmp_path):
    uri = "sqlite:///" + str(tmp_path / "new" / "mlflow.db")
    procs = [subprocess.Popen([sys.executable, "-c", CODE, uri, str(k)], cwd=ROOT,
                              env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for _, e in outs]
    runs = Tracker(uri).runs("claw")
    assert (sorted(r.tags["job_id"] for r in runs)
            == sorted(f"job-{k}-{i}" for k in range(2) for i in range(3)))

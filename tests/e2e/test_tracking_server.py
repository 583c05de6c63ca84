"""A grid against an `mlflow server` the test starts on localhost, its artifacts proxied by the server:
nothing is written to a store or artifact folder of the grid's own (a cluster's driver needs no shared file
system), the runs, checkpoints and learning curves come back through the server (the REST API too), and
`harness report` builds from it."""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
import torch

from harness.tracking import Tracker
from tests.faults import environment, free_port, harness, make_site, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.ci]  # CI runs it after the default suite


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("mlflow_server")
    port = free_port()
    mlflow = str(Path(sys.executable).parent / "mlflow")
    proc = subprocess.Popen([mlflow, "server", "--backend-store-uri", f"sqlite:///{root / 'server.db'}",
                             "--artifacts-destination", str(root / "artifacts"), "--host", "127.0.0.1",
                             "--port", str(port), "--workers", "1"],
                            cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}"

    def healthy() -> bool:
        if proc.poll() is not None:
            raise RuntimeError(f"mlflow server exited: {proc.stderr.read()[-3000:]}")
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                return r.status == 200
        except OSError:
            return False

    try:
        wait_until(healthy, 120, "the mlflow server's health check")
        yield url, root
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_a_grid_logs_through_a_tracking_server_and_reports_from_it(server, tmp_path):
    url, server_root = server
    env = environment(make_site(tmp_path / "site"), tmp_path, tmp_path)
    cwd = tmp_path / "work"
    cwd.mkdir()
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--methods", "mse,nan_loss", "--workers",
                "2", "--tracking-uri", url, cwd=cwd, env=env)
    assert r.returncode == 2, r.stderr[-3000:]  # the two NaN jobs fail; the two mse jobs finish
    assert f"tracking {url}" in r.stdout
    assert not (cwd / "results" / "mlflow.db").exists() and not (cwd / "results" / "artifacts").exists()
    tracker = Tracker(url)
    runs = tracker.runs("faults")
    assert len(runs) == 2 and all(run.artifact_uri.startswith("mlflow-artifacts:") for run in runs)
    assert len(tracker.runs("faults", status="FAILED")) == 2
    # the checkpoint went through the server into its artifact store, and comes back from it
    stored = list((server_root / "artifacts").rglob("model.pt"))
    assert len(stored) == 2
    path = tracker.download(runs[0].run_id, "model.pt", tmp_path / "dl")
    assert path.read_bytes() == next(p for p in stored if runs[0].run_id in str(p)).read_bytes()
    assert torch.load(path, map_location="cpu", weights_only=False)
    # the training loss curve, through the REST API as any client would read it
    query = f"run_id={runs[0].run_id}&metric_key=curve/train/loss&max_results=10000"
    with urllib.request.urlopen(f"{url}/api/2.0/mlflow/metrics/get-history?{query}", timeout=10) as resp:
        history = json.load(resp)["metrics"]
    rest = sorted((int(m["step"]), m["value"]) for m in history)
    assert rest == tracker.curve(runs[0].run_id, "train/loss") and len(rest) >= 4
    # the same grid again: everything done, nothing trained
    again = harness("run", "--suite", "faults", "--budget", "smoke", "--methods", "mse", "--tracking-uri",
                    url, cwd=cwd, env=env)
    assert again.returncode == 0 and "2 done, 0 to run" in again.stdout
    rep = harness("report", "--suite", "faults", "--tracking-uri", url, cwd=cwd, env=env)
    assert rep.returncode == 0, rep.stderr[-3000:]
    assert (cwd / "reports" / "index.md").is_file()

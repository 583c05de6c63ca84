"""``--executor ray`` on a Ray cluster the test starts (2 CPUs, stopped after): the claw smoke grid gives the
same metrics, run for run, as the local pool, and again when run a second time; a worker killed in a job is
retried once, then FAILED; a NaN loss is FAILED and the grid goes on."""

from __future__ import annotations

import json
import secrets
import subprocess
import sys
from pathlib import Path

import pytest

from harness.tracking import Tracker
from tests.faults import environment, free_port, harness, make_site, results

pytest.importorskip("ray")
pytestmark = [pytest.mark.slow, pytest.mark.ci]  # 2.5 minutes: CI runs it after the default suite

# 14 jobs, 8 trainings: diffusion_bc's DDIM and diffusion_x's two sampler variants are evaluated on
# diffusion_bc's models
CLAW = ("run", "--suite", "claw", "--budget", "smoke", "--archs", "mlp_sieve",
        "--methods", "mse,discretised,kmeans_residual,diffusion_bc,diffusion_x")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray head with 2 CPUs, its address and the environment its workers import from."""
    root = tmp_path_factory.mktemp("ray")
    site = make_site(root / "site")
    faults = root / "faults"
    faults.mkdir()
    env = environment(site, root, faults)
    # Ray 2.61 authenticates every cluster; its nodes and drivers share it
    env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    address = f"127.0.0.1:{free_port()}"
    ray = str(Path(sys.executable).parent / "ray")
    start = subprocess.run([ray, "start", "--head", "--num-cpus", "2", "--num-gpus", "0", "--port",
                            address.split(":")[1], "--include-dashboard", "false", "--disable-usage-stats",
                            "--system-config", json.dumps({"worker_niceness": 0})],
                           env=env, capture_output=True, text=True, timeout=180, check=False)
    assert start.returncode == 0, start.stderr[-3000:]
    try:
        yield address, env
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120, check=False)


def metrics_by_job(uri: str, suite: str) -> dict[str, list[dict[str, float]]]:
    out: dict[str, list[dict[str, float]]] = {}
    for run in sorted(Tracker(uri).runs(suite, superseded=True), key=lambda r: r.run_id):  # reruns too
        out.setdefault(run.tags["job_id"], []).append(results(run.metrics))
    return out


def test_ray_gives_the_local_pools_metrics_run_for_run_and_again_when_run_twice(cluster, tmp_path):
    address, env = cluster
    local, remote = tmp_path / "local", tmp_path / "ray"
    for d in (local, remote):
        d.mkdir()
    r = harness(*CLAW, "--workers", "2", cwd=local, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    for extra in ((), ("--rerun",)):
        r = harness(*CLAW, "--executor", "ray", "--address", address, *extra, cwd=remote, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "14 finished, 0 failed" in r.stdout
    mine = metrics_by_job("sqlite:///" + str(local / "results" / "mlflow.db"), "claw")
    theirs = metrics_by_job("sqlite:///" + str(remote / "results" / "mlflow.db"), "claw")
    assert sorted(mine) == sorted(theirs) and len(mine) == 14
    for job_id, (metrics,) in mine.items():
        first, second = theirs[job_id]
        assert first == metrics, job_id  # bit for bit, as the local pool
        assert second == metrics, job_id  # and again
        assert len(metrics) > 10
    # the artifacts came back from the workers and were stored by the driver
    run = Tracker("sqlite:///" + str(remote / "results" / "mlflow.db")).runs("claw")[0]
    assert {f.path for f in Tracker("sqlite:///" + str(remote / "results" / "mlflow.db"))
            .client.list_artifacts(run.run_id)} >= {"model.pt", "summary.json"}


def test_ray_retries_a_killed_worker_once_then_fails_it_and_fails_nan_losses(cluster, tmp_path):
    address, env = cluster
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--methods",
                "mse,kill_once,kill_always,nan_loss", "--executor", "ray", "--address", address, cwd=tmp_path,
                env=env)
    assert r.returncode == 4, r.stderr[-3000:]
    uri = "sqlite:///" + str(tmp_path / "results" / "mlflow.db")
    finished = {run.tags["job_id"].split("__")[2] for run in Tracker(uri).runs("faults")}
    assert finished == {"mse", "kill_once"} and len(Tracker(uri).runs("faults")) == 4
    failed = Tracker(uri).runs("faults", status="FAILED")
    reasons = sorted(run.tags["failure_reason"] for run in failed)
    assert len(reasons) == 4
    assert reasons[0].startswith("NonFiniteLoss") and reasons[1].startswith("NonFiniteLoss")
    assert reasons[2:] == ["Ray worker died (WorkerCrashedError), on each of its 2 attempts"] * 2
    faults = Path(env["HARNESS_FAULTS_DIR"])
    assert len(list(faults.glob("KillAlways-s0-*"))) == 2 and len(list(faults.glob("KillOnce-s0-*"))) == 1


def test_ray_evaluates_a_sampling_variant_on_the_model_a_finished_run_stored(cluster, tmp_path):
    address, env = cluster
    base = ("run", "--suite", "claw", "--budget", "smoke", "--archs", "mlp_sieve", "--seeds", "1",
            "--executor", "ray", "--address", address)
    first = harness(*base, "--methods", "diffusion_bc", cwd=tmp_path, env=env)
    assert first.returncode == 0, first.stderr[-3000:]
    then = harness(*base, "--methods", "diffusion_bc,diffusion_x", cwd=tmp_path, env=env)
    assert then.returncode == 0, then.stderr[-3000:]
    assert ("1 of 1 trainings loaded from finished runs" in then.stdout
            and "2 finished, 0 failed" in then.stdout)
    runs = Tracker("sqlite:///" + str(tmp_path / "results" / "mlflow.db")).runs("claw")
    bc = next(r for r in runs if r.tags["method"] == "diffusion_bc" and r.tags.get("sampler", "{}") == "{}")
    variants = [r for r in runs if r.tags["method"] == "diffusion_x"]
    assert len(variants) == 2 and all(r.tags["model_from_run"] == bc.run_id for r in variants)


def test_a_cluster_that_cannot_be_reached_is_one_clear_error(tmp_path):
    env = environment(make_site(tmp_path / "site"), tmp_path, tmp_path)
    r = harness("run", "--suite", "faults", "--budget", "smoke", "--methods", "mse", "--executor", "ray",
                "--address", f"127.0.0.1:{free_port()}", cwd=tmp_path, env=env, timeout=300)
    assert r.returncode == 2
    assert "--executor ray: cannot start Ray at 127.0.0.1:" in r.stderr and "Traceback" not in r.stderr

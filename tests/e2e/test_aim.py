"""The aim suite end to end at smoke: build a small set, run the whole grid, render its tables and figure."""

import pandas as pd
import pytest

from harness.protocol import expand
from harness.registry import SUITES
from harness.tracking import Tracker
from tests.e2e.test_kitchen import harness

#: a small set (3 episodes, the last cut) and 5-second evaluation episodes keep the grid to minutes
SMALL = {"HARNESS_AIM_TUPLES": "1200", "HARNESS_AIM_EPISODE_SECONDS": "5", "OMP_NUM_THREADS": "1"}


def test_aim_grid_is_the_papers_on_both_encoders():
    jobs = expand(SUITES.get("aim"), "paper")
    cells = {(j.encoder, j.method, j.arch) for j in jobs}
    assert {(e, m) for e, m, _ in cells} == {(e, m) for e in ("cnn", "resnet18") for m in (
        "mse", "discretised", "kmeans_residual", "ebm_dfo", "diffusion_bc", "diffusion_x")}
    assert {a for *_, a in cells} == {"mlp_sieve"} and {j.seed for j in jobs} == {0, 1, 2}
    by = {(j.encoder, j.method): j for j in jobs if j.seed == 0}
    assert by[("cnn", "diffusion_bc")].method_config["n_timesteps"] == 20
    assert dict(by[("cnn", "diffusion_x")].sampler) == {"M": 16}
    cnn, resnet = by[("cnn", "mse")].budget_config, by[("resnet18", "mse")].budget_config
    assert ((cnn["epochs"], cnn["lr"], cnn["lr_schedule"], cnn["eval_fractions"])
            == (500, 1e-4, "cosine", [0.5]))
    assert ((resnet["epochs"], resnet["lr_schedule"], resnet["eval_fractions"])
            == (100, "constant", [0.2, 0.4, 0.6, 0.8]))
    assert by[("cnn", "mse")].id != by[("resnet18", "mse")].id


#: CI's part of the grid (both encoders, the mixed-action mse, diffusion and its variant; 50 s, after the
#: default suite); the whole smoke grid is the slow test
PART = "mse,diffusion_bc,diffusion_x"


@pytest.mark.parametrize("methods", [pytest.param(PART, id="part", marks=[pytest.mark.slow, pytest.mark.ci]),
                                     pytest.param("", id="whole", marks=pytest.mark.slow)])
def test_aim_smoke_grid_runs_and_renders(workdir, methods):
    data = harness("data", "aim", "--tuples", "1200", cwd=workdir, **SMALL)
    assert data.returncode == 0, data.stderr[-3000:]
    assert "1,200 tuples, 3 episodes" in data.stdout
    subset = ("--methods", methods) if methods else ()
    n = len(expand(SUITES.get("aim"), "smoke", methods=methods.split(",") if methods else None))
    run = harness("run", "--suite", "aim", "--budget", "smoke", "--workers", "2", *subset, cwd=workdir,
                  **SMALL)
    assert run.returncode == 0, run.stderr[-3000:]
    assert f"{n} finished, 0 failed" in run.stdout
    runs = Tracker("sqlite:///" + str(workdir / "results" / "mlflow.db")).runs("aim")
    assert len(runs) == n
    for r in runs:
        assert r.metrics["kills_per_minute"] >= 0 and r.metrics["latency_ms"] > 0
        assert {"action_w_1", "action_w_16", "action_w_32", "frames_missed"} <= set(r.metrics)
        assert r.params["encoder.name"] in ("cnn", "resnet18")
    report = harness("report", "--suite", "aim", cwd=workdir, **SMALL)
    assert report.returncode == 0, report.stderr[-3000:]
    out = workdir / "reports" / "aim" / "smoke"
    table = (out / "aim_main.md").read_text()
    assert "6-layer CNN" in table and "ResNet18" in table and "| human" in table
    assert "Paper Game score" in (out / "aim_paper.md").read_text()
    assert (out / "aim_episode.png").stat().st_size > 10_000
    frame = pd.read_parquet(workdir / "results" / "runs.parquet")
    assert (frame["experiment"] == "aim").sum() == n and "metrics.kills_per_minute" in frame

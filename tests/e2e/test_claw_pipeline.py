"""The whole pipeline on the claw suite at the smoke budget: run, resume, report."""

import subprocess
import sys
from pathlib import Path

from harness.protocol import expand
from harness.registry import SUITES
from harness.tracking import Tracker

HARNESS = [sys.executable, "-m", "harness.cli"]
ROOT = Path(__file__).resolve().parents[2]


def harness(*args, cwd):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "HOME": str(cwd), "MPLBACKEND": "Agg"}
    return subprocess.run([*HARNESS, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
                          check=False)


def test_run_resume_and_report(workdir):
    n = len(expand(SUITES.get("claw"), "smoke"))
    first = harness("run", "--suite", "claw", "--budget", "smoke", "--workers", "2", cwd=workdir)
    assert first.returncode == 0, first.stderr[-3000:]
    assert f"0 done, {n} to run" in first.stdout
    assert f"{n} finished, 0 failed" in first.stdout

    tracker = Tracker("sqlite:///" + str(workdir / "results" / "mlflow.db"))
    runs = tracker.runs("claw")
    assert len(runs) == n
    run = runs[0]
    assert run.status == "FINISHED"
    for tag in ("suite", "budget", "job_id", "git_sha", "version.torch", "version.numpy", "version.mujoco",
                "dataset_fingerprint"):
        assert run.tags.get(tag), tag
    assert run.params["budget.name"] == "smoke" and run.params["budget.lr"] == "0.001"
    assert run.params["arch"] in ("basic_mlp", "mlp_sieve") and run.params["env"] == "claw-v0"
    diffusion = next(r for r in runs if r.tags["method"] == "diffusion_bc")
    assert diffusion.params["method_config.n_timesteps"] == "50"
    assert 0.0 <= run.metrics["valid_share"] <= 1.0 and run.metrics["wasserstein"] > 0
    assert (workdir / "results" / "artifacts" / "claw").is_dir()
    assert not (workdir / "results" / "staging").exists()

    second = harness("run", "--suite", "claw", "--budget", "smoke", cwd=workdir)
    assert second.returncode == 0, second.stderr[-3000:]
    assert f"{n} done, 0 to run" in second.stdout
    assert len(tracker.runs("claw", status=None)) == n  # nothing trained twice

    rep = harness("report", cwd=workdir)
    assert rep.returncode == 0, rep.stderr[-3000:]
    out = workdir / "reports"
    figures = ("claw_methods", "claw_full", "claw_sampling", "claw_cfg", "claw_energy")
    for f in ("claw/smoke/claw_metrics.md", "claw/smoke/claw_metrics.tex", "index.md",
              *(f"claw/smoke/{name}.{ext}" for name in figures for ext in ("png", "pdf"))):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    md = (out / "claw/smoke/claw_metrics.md").read_text()
    assert "| diffusion_bc | mlp_sieve |" in md and "| mse | basic_mlp |" in md
    index = (out / "index.md").read_text()
    assert "budget `smoke`" in index and "claw-synthetic-20000" in index and runs[0].run_id in index
    assert "| diffusion_cfg (w=8) | mlp_sieve |" in md and "| ebm_langevin | mlp_sieve |" in md
    import csv

    assert len(list(csv.DictReader((workdir / "results" / "runs.csv").open()))) == n
    # sampling variants share one trained model: the training seconds are identical (diffusion_bc: the paper's
    # sampler and DDIM; diffusion_x: M = 8 and 32; diffusion_kde)
    variants = [r for r in runs if r.tags["method"] in ("diffusion_bc", "diffusion_x", "diffusion_kde")
                and r.tags["arch"] == "mlp_sieve" and r.tags["seed"] == "0"]
    assert len(variants) == 5 and len({r.metrics["train/seconds"] for r in variants}) == 1
    assert len({r.tags["trained_with"] for r in variants}) == 1


def test_bad_input_fails_with_one_line_before_training(workdir):
    for args, expect in [
        (("run", "--suite", "nope"), "valid suites: aim, claw"),
        (("run", "--suite", "claw", "--methods", "diffusion_bcc"), "did you mean 'diffusion_bc'"),
        (("run", "--suite", "claw", "--budget", "huge"), "valid budgets: smoke, quick, paper"),
        (("run", "--suite", "claw", "--tracking-uri", "http://127.0.0.1:9"),
         "cannot reach the tracking store"),
        (("list", "things"), "valid choices: methods, envs, suites"),
    ]:
        r = harness(*args, cwd=workdir)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0], (args, r.stderr)
    assert not (workdir / "results" / "mlflow.db").exists()


def test_unwritable_report_dir(workdir):
    blocker = workdir / "file"
    blocker.write_text("x")
    r = harness("report", "--out", str(blocker / "sub"), cwd=workdir)
    assert r.returncode == 2 and "cannot create the output directory" in r.stderr


def test_list_shows_registered_names(workdir):
    r = harness("list", "methods", cwd=workdir)
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.splitlines()]
    assert {"mse", "diffusion_bc"} <= set(names)

"""`harness run --dry-run [--json]`, `harness data NAME` for any env with a data builder, and a report
over a store holding runs of a suite that is no longer registered."""

import json

import pytest

from harness.cli import main
from harness.protocol import expand
from harness.registry import SUITES


def test_dry_run_prints_every_job_id_and_touches_nothing(workdir, capsys):
    assert main(["run", "--suite", "kitchen", "--budget", "paper", "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    jobs = expand(SUITES.get("kitchen"), "paper")
    assert out[:-1] == [j.id for j in jobs]
    assert out[-1].startswith(f"{len(jobs)} jobs, ") and "trainings" in out[-1]
    assert not (workdir / "results").exists()


def test_dry_run_json_gives_each_jobs_resolved_config(workdir, capsys):
    assert main(["run", "--suite", "kitchen", "--budget", "quick", "--methods", "diffusion_kde,ebm_dfo",
                 "--dry-run", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    jobs = {j.id: j for j in expand(SUITES.get("kitchen"), "quick", methods=["diffusion_kde", "ebm_dfo"])}
    assert [r["job_id"] for r in rows] == list(jobs)
    kde = next(r for r in rows if r["method"] == "diffusion_kde")
    assert kde["sampler_options"]["kde_samples"] == 4 and kde["sampler_options"]["kde_bandwidth"] == 0.4
    assert kde["trains_as"] == "diffusion_bc" and kde["budget"]["max_steps"] == 4000
    assert kde["method_config"]["n_timesteps"] == 50
    assert kde["env_config"]["obs_shape"] == [2, 30] and kde["env_config"]["action_dim"] == 9
    ebm = next(r for r in rows if r["method"] == "ebm_dfo")
    assert ebm["method_config"]["counter_examples"] == 8 and ebm["budget"]["n_seeds"] == 1
    assert not (workdir / "results").exists()


def test_seed_ids_run_some_seeds_of_the_grid(workdir, capsys):
    argv = ["run", "--suite", "kitchen", "--budget", "paper", "--methods", "mse,diffusion_bc", "--dry-run"]
    assert main([*argv, "--seed-ids", "2, 0"]) == 0
    out = capsys.readouterr().out.splitlines()
    every = expand(SUITES.get("kitchen"), "paper", methods=["mse", "diffusion_bc"])
    assert out[:-1] == [j.id for j in every if j.seed in (0, 2)] and len(out) - 1 == 2 * len(every) // 3
    for bad in ("3", "x", "-1"):
        assert main([*argv, "--seed-ids", bad]) == 2
        assert (f"--seed-ids: {bad!r} is not a seed of this grid; its seeds: 0, 1, 2"
                in capsys.readouterr().err)
    assert main([*argv, "--seeds", "4", "--seed-ids", "3"]) == 0
    assert all("__s3__" in line for line in capsys.readouterr().out.splitlines()[:-1])
    assert not (workdir / "results").exists()


def test_json_without_dry_run_is_refused(workdir, capsys):
    assert main(["run", "--suite", "claw", "--json"]) == 2
    assert "--json goes with --dry-run" in capsys.readouterr().err


def test_a_device_that_is_not_here_is_refused_before_anything_runs(workdir, capsys):
    import torch

    assert main(["run", "--suite", "claw", "--budget", "smoke", "--device", "tpu"]) == 2
    assert "valid devices: auto, cpu, cuda" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["run", "--suite", "claw", "--budget", "smoke", "--device", "cuda"]) == 2
        assert "no CUDA device" in capsys.readouterr().err
    assert not (workdir / "results").exists()


@pytest.mark.parametrize(("argv", "expect"), [
    (["data", "claw-v0"], "env claw-v0 declares no data builder"),
    (["data", "kitchn"], "did you mean 'kitchen'"),
    (["data", "--demos", "5", "kitchn"], "did you mean 'kitchen'"),
    (["data", "--demos", "0", "kitchen"], "--demos must be positive"),
    (["data"], "valid choices: aim, kitchen"),
    (["data", "kitchen", "--demos", "0"], "--demos must be positive"),
    (["data", "kitchen-v0", "--name", "../x", "--import", "x"], "--name '../x'"),
])
def test_data_errors_are_one_line(workdir, capsys, argv, expect):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0]


def test_data_help_lists_the_builders_options(capsys):
    with pytest.raises(SystemExit) as e:
        main(["data", "kitchen", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--demos", "--seed", "--rebuild", "--import", "--layout", "--name", "--workers", "--json"):
        assert flag in out, flag


def test_report_skips_runs_of_an_unregistered_suite_with_a_warning(workdir):
    from harness.report.build import build_reports
    from harness.tracking import JobRecord, Tracker

    tracker = Tracker("sqlite:///" + str(workdir / "mlflow.db"))
    tracker.log_job(JobRecord("gone__claw-v0__mse__mlp_sieve__default__s0__smoke__00000000", "gone",
                              "FINISHED", {"suite": "gone"}, {"valid_share": 1.0},
                              {"budget": "smoke", "method": "mse", "arch": "mlp_sieve", "seed": "0"}))
    warnings = []
    index = build_reports(tracker, workdir / "reports", results=workdir / "results", warn=warnings.append)
    assert index.is_file()
    assert len(warnings) == 1 and "1 runs of suite 'gone'" in warnings[0] and "unknown suite" in warnings[0]


@pytest.mark.parametrize(("argv", "expect"), [
    (["rescore"], "--suite is required; valid suites:"),
    (["rescore", "--suite", "kitchn"], "did you mean 'kitchen'"),
    (["rescore", "--suite", "kitchen", "--workers", "0"], "--workers must be at least 1, not 0"),
])
def test_rescore_errors_are_one_line_and_touch_no_store(workdir, capsys, argv, expect):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0]
    assert not (workdir / "results").exists()


@pytest.mark.parametrize(("argv", "expect"), [
    (["--seeds", "0"], "--seeds must be at least 1, not 0 (leave it out for the budget's own seed count)"),
    (["--seeds", "-2"], "--seeds must be at least 1, not -2"),
    (["--workers", "0"], "--workers must be at least 1, not 0 (leave it out for one worker per CPU core)"),
    (["--workers", "-1"], "--workers must be at least 1, not -1"),
    (["--precision", "half"], "--precision: 'half' is not a precision; valid: auto, float32, bfloat16"),
])
def test_bad_run_options_are_one_line_and_write_nothing(workdir, capsys, argv, expect):
    assert main(["run", "--suite", "claw", "--budget", "smoke", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not list(workdir.iterdir())


def test_every_kitchen_paper_job_trains_in_float32_unless_told(workdir, capsys, monkeypatch):
    import torch

    from harness import precision

    argv = ["run", "--suite", "kitchen", "--budget", "paper", "--dry-run", "--json"]
    rows = {}
    for choice in ("", "float32", "bfloat16", "auto"):
        assert main([*argv, *(["--precision", choice] if choice else [])]) == 0
        rows[choice] = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows[""]) == len(expand(SUITES.get("kitchen"), "paper"))
    assert {r["budget"]["precision"] for r in rows[""]} == {"float32"}
    assert [r["job_id"] for r in rows["float32"]] == [r["job_id"] for r in rows[""]]
    # bfloat16 is another config, so other job ids
    assert {r["budget"]["precision"] for r in rows["bfloat16"]} == {"bfloat16"}
    assert not {r["job_id"] for r in rows["bfloat16"]} & {r["job_id"] for r in rows[""]}
    # auto: bfloat16 only where the hardware computes it (the device here is the CPU unless CUDA is seen)
    native = precision.native_bfloat16("cuda" if torch.cuda.is_available() else "cpu")
    assert {r["budget"]["precision"] for r in rows["auto"]} == {"bfloat16" if native else "float32"}
    monkeypatch.setattr(precision, "native_bfloat16", lambda device: True)
    assert main([*argv[:-1], "--precision", "auto"]) == 0
    assert "trainings in bfloat16" in capsys.readouterr().out.splitlines()[-1]
    assert not (workdir / "results").exists()


def test_bfloat16_on_a_cpu_without_it_is_refused_before_training(workdir, capsys, monkeypatch):
    import dataclasses
    from types import SimpleNamespace

    from harness import executor, precision

    monkeypatch.setattr(precision, "cpu_flags", lambda cpuinfo=None: frozenset({"avx", "avx2", "fma"}))
    argv = ["run", "--suite", "claw", "--budget", "smoke", "--archs", "mlp_sieve", "--device", "cpu"]
    assert main([*argv, "--precision", "bfloat16"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bfloat16 training on this CPU: it has no native bfloat16" in err[0], err
    assert "about 20x slower than float32" in err[0] and "measured on an AVX2 CPU" in err[0]
    assert "--allow-slow-precision" in err[0]
    assert not list(workdir.iterdir())
    # a budget that asks for bfloat16 is refused the same way
    claw = SUITES.get("claw")
    budgets = tuple(dataclasses.replace(b, precision="bfloat16") if b.name == "smoke" else b
                    for b in claw.budgets)
    monkeypatch.setitem(SUITES._entries, "claw", dataclasses.replace(claw, budgets=budgets))
    assert main(argv) == 2
    assert "it has no native bfloat16" in capsys.readouterr().err
    assert not list(workdir.iterdir())
    # --precision float32 wins over the budget; --allow-slow-precision trains in bfloat16 anyway (the grid
    # itself is not run here: what it would train is)
    ran = []
    monkeypatch.setattr(executor, "run_grid", lambda jobs, *a, **kw: ran.append(jobs) or SimpleNamespace(
        finished=len(jobs), failed=0, skipped=0))
    for extra, trained in ((["--precision", "float32"], "float32"), (["--allow-slow-precision"], "bfloat16")):
        assert main([*argv, *extra]) == 0
        assert {j.budget_config["precision"] for j in ran[-1]} == {trained}
        assert f"on cpu, in {trained}; tracking" in capsys.readouterr().out

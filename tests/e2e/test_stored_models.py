"""A task whose model a finished run stored loads it instead of training: a suite of sampling variants
(``Suite.trains_with``) evaluates the model another suite trained, timed at batch 1
(``Suite.time_actions``)."""

import dataclasses
import json

import pytest

from harness.cli import main
from harness.registry import SUITES
from harness.specs import GridEntry
from harness.tracking import Tracker


def _default(runs):
    """The run of the paper's sampler among a diffusion cell's (the claw grid also samples it by DDIM)."""
    (run,) = [r for r in runs if json.loads(r.tags["sampler"]) == {}]
    return run


@pytest.fixture
def variants_suite():
    """``claw-variants``: claw's diffusion model sampled with all 50 steps and a respaced 5."""
    claw = SUITES.get("claw")
    suite = dataclasses.replace(claw, name="claw-variants", trains_with="claw", time_actions=4, feeds=(),
                                grid=(GridEntry.of("diffusion_bc", ("mlp_sieve",),
                                                   samplers=[{}, {"steps": 5}]),))
    SUITES.add(suite.name, suite)
    yield suite
    SUITES._entries.pop(suite.name)


def test_a_suite_of_sampling_variants_evaluates_the_stored_model(workdir, capsys, variants_suite):
    grid = ("--budget", "smoke", "--archs", "mlp_sieve", "--workers", "1", "--seeds", "1")
    assert main(["run", "--suite", "claw", "--methods", "diffusion_bc", *grid]) == 0
    capsys.readouterr()
    assert main(["run", "--suite", "claw-variants", *grid]) == 0
    out = capsys.readouterr().out
    assert ("1 of 1 trainings loaded from finished runs: claw__claw-v0__diffusion_bc__mlp_sieve__default__s0"
            in out)

    tracker = Tracker()
    trained = _default(tracker.runs("claw"))
    variants = {json.loads(r.tags["sampler"]).get("steps", 0): r for r in tracker.runs("claw-variants")}
    assert set(variants) == {0, 5}
    for run in variants.values():
        assert run.tags["model_from_run"] == trained.run_id
        assert run.tags["trained_with"] == trained.tags["job_id"]
        assert run.metrics["train/reused_model"] == 1.0
        assert run.metrics["sampling_ms"] > 0 and run.metrics["timing/calls"] == 4
    # the same model, the same evaluation seed: the default sampler scores exactly what the training run
    # scored
    scored = [k for k in trained.metrics if not k.startswith(("train/", "eval/", "job/"))]
    assert scored and all(variants[0].metrics[k] == trained.metrics[k] for k in scored)
    # and the respaced sampler is another sampler of it
    assert any(variants[5].metrics[k] != trained.metrics[k] for k in scored)


def test_a_suite_must_train_with_a_suite_of_its_env():
    from harness.protocol import ProtocolError, check_suite

    bad = dataclasses.replace(SUITES.get("claw"), name="claw-bad", trains_with="kitchen")
    with pytest.raises(ProtocolError, match="same env"):
        check_suite(bad)


def test_rerun_with_reuse_models_evaluates_the_stored_model_again(workdir, capsys):
    """``--rerun --reuse-models`` evaluates a finished job again with the model its run stored (the same
    scores: the same model, the same evaluation seed); a plain ``--rerun`` trains again; alone it is an
    error."""
    grid = ("run", "--suite", "claw", "--methods", "diffusion_bc", "--budget", "smoke", "--archs",
            "mlp_sieve", "--workers", "1", "--seeds", "1")
    assert main([*grid]) == 0
    first = _default(Tracker().runs("claw"))
    capsys.readouterr()
    assert main([*grid, "--rerun", "--reuse-models"]) == 0
    out = capsys.readouterr().out
    assert "1 of 1 trainings loaded from finished runs" in out and "2 finished, 0 failed" in out
    again = _default([r for r in Tracker().runs("claw") if r.run_id != first.run_id])
    assert again.tags["model_from_run"] == first.run_id and again.metrics["train/reused_model"] == 1.0
    scored = [k for k in first.metrics if not k.startswith(("train/", "eval/", "job/"))]
    assert scored and all(again.metrics[k] == first.metrics[k] for k in scored)
    assert main([*grid, "--rerun"]) == 0
    assert "loaded from finished runs" not in capsys.readouterr().out
    assert main([*grid, "--reuse-models"]) == 2
    assert "--reuse-models goes with --rerun" in capsys.readouterr().err

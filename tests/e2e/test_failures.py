"""A failing job is recorded as FAILED with its reason and does not stop the others."""

from dataclasses import dataclass

import torch

from harness.executor import run_grid
from harness.protocol import expand
from harness.registry import METHODS, SUITES
from harness.specs import Budget, GridEntry, Suite
from harness.tracking import Tracker
from methods.mse import MSE


@dataclass(frozen=True)
class NaNConfig:
    """No options."""


class NaNMethod(MSE):
    """Always produces a NaN loss."""

    Config = NaNConfig

    def loss(self, obs, actions, gen):
        return super().loss(obs, actions, gen) * torch.tensor(float("nan"))


def test_nan_loss_is_a_failed_run_and_the_grid_goes_on(workdir):
    if "nan_test" not in METHODS:
        METHODS.add("nan_test", NaNMethod)
    suite = Suite("failtest", "claw-v0", "test", (GridEntry.of("nan_test", ["basic_mlp"]),
                                                 GridEntry.of("mse", ["basic_mlp"])),
                  (Budget(name="smoke", epochs=1, batch_size=32, max_steps=2, max_train_examples=64,
                          n_eval=16, n_seeds=1),))
    if "failtest" not in SUITES:
        SUITES.add("failtest", suite)
    tracker = Tracker("sqlite:///" + str(workdir / "results" / "mlflow.db"))
    summary = run_grid(expand(suite, "smoke"), tracker, workers=1)
    assert (summary.finished, summary.failed) == (1, 1)
    job_id, reason = summary.failures[0]
    assert "nan_test" in job_id and "non-finite training loss" in reason
    failed = tracker.runs("failtest", status="FAILED")
    assert len(failed) == 1 and "non-finite" in failed[0].tags["failure_reason"]
    # a failed job is not "done": the next run tries it again
    again = run_grid(expand(suite, "smoke"), tracker, workers=1)
    assert (again.skipped, again.failed) == (1, 1)

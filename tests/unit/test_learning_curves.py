"""A job evaluates its model at its budget's eval_fractions; the points travel as stepped metrics."""

import dataclasses

import pytest

from harness.job import run_task
from harness.protocol import expand
from harness.registry import SUITES
from harness.specs import Budget, Changes
from harness.tracking import Tracker


def gridworld_jobs(fractions):
    suite = SUITES.get("gridworld-cfg")
    entry = dataclasses.replace(suite.grid[0], samplers=((("w", 0.0),), (("w", 4.0),)),
                                budget_overrides=(("smoke", Changes.of(
                                    budget={"eval_fractions": fractions, "max_steps": 40})),))
    return expand(dataclasses.replace(suite, grid=(entry,)), "smoke", seeds=1)


def test_each_job_gets_its_curve_points_and_the_final_result_is_unchanged(tmp_path):
    jobs = gridworld_jobs((0.25, 0.5))
    assert [j.budget_config["eval_fractions"] for j in jobs] == [[0.25, 0.5]] * 2
    records = run_task(jobs, tmp_path / "a")
    assert [r.status for r in records] == ["FINISHED", "FINISHED"]
    batch = jobs[0].budget_config["batch_size"]
    for rec in records:
        # steps 10, 20 of 40
        assert [s for s, _ in rec.series["learnt_p_right_o1"]] == [10 * batch, 20 * batch]
        losses = rec.series["train/loss"]
        assert len(losses) == 40 and losses[-1][0] == 40 * batch
        assert rec.metrics["train/samples"] == 40 * batch
    # evaluating along the way changes neither the training nor the final evaluation
    plain = run_task(gridworld_jobs(()), tmp_path / "b")
    for with_curve, without in zip(records, plain, strict=True):
        assert with_curve.metrics["learnt_p_right_o1"] == without.metrics["learnt_p_right_o1"]
        assert with_curve.metrics["train/final_loss"] == without.metrics["train/final_loss"]
        assert "learnt_p_right_o1" not in without.series


def test_variants_of_one_model_may_have_their_own_curve_points(tmp_path):
    """A costly sampling variant (diffusion_kde at paper) is evaluated at the end only; it still shares
    the model its task trains, which stops at every point any of its variants asks for."""
    curved, plain = gridworld_jobs((0.25, 0.5))[0], gridworld_jobs(())[1]
    from harness.job import train_key

    assert train_key(curved) == train_key(plain)
    records = run_task([plain, curved], tmp_path / "a")  # the first job has no curve points
    assert [r.status for r in records] == ["FINISHED", "FINISHED"]
    batch = curved.budget_config["batch_size"]
    assert "learnt_p_right_o1" not in records[0].series
    assert [s for s, _ in records[1].series["learnt_p_right_o1"]] == [10 * batch, 20 * batch]
    assert records[0].tags["trained_with"] == records[1].tags["trained_with"]
    assert records[0].metrics["train/final_loss"] == records[1].metrics["train/final_loss"]


def test_curves_are_logged_as_stepped_metrics(tmp_path):
    rec = run_task(gridworld_jobs((0.5,)), tmp_path / "stage")[0]
    tracker = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    run_id = tracker.log_job(rec)
    assert tracker.curve(run_id, "learnt_p_right_o1") == rec.series["learnt_p_right_o1"]
    assert tracker.curve(run_id, "train/loss") == rec.series["train/loss"]
    final = next(r for r in tracker.runs("gridworld-cfg") if r.run_id == run_id)
    assert final.metrics["learnt_p_right_o1"] == rec.metrics["learnt_p_right_o1"]  # the final value, step 0


def test_eval_fractions_are_checked():
    with pytest.raises(ValueError, match="eval_fractions must increase within"):
        Budget(name="smoke", eval_fractions=(0.5, 0.25))
    with pytest.raises(ValueError, match="eval_fractions must increase within"):
        Budget(name="smoke", eval_fractions=(1.0,))


def test_the_validation_loss_tracks_held_out_demonstrations_and_shows_overfitting():
    """Fit 32 examples of random actions: the training loss falls toward 0 while the loss on held-out
    examples (other random actions) stays high; the validation loss is logged validation_points times
    and does not change the training."""
    import numpy as np

    from harness.api import Dataset
    from harness.registry import METHODS
    from methods.base import VALIDATION_POINTS, validation_points

    rng = np.random.default_rng(0)

    def data(n):
        return Dataset("toy", rng.normal(size=(n, 2, 4)).astype(np.float32),
                       rng.normal(size=(n, 2)).astype(np.float32), "fp")

    train, held_out = data(32), data(256)
    budget = Budget(name="smoke", epochs=300, batch_size=32, lr=1e-3, lr_schedule="constant")
    cls = METHODS.get("mse")
    points = []
    m = cls(cls.Config(), (2, 4), 2, "mlp_sieve", seed=0)
    out = m.fit(train, budget, validation=held_out, on_validation=lambda s, v: points.append((s, v)))
    # a quarter of the 9,600 training examples' worth of passes over 256 held-out ones: 9 points
    assert validation_points(300, 32, 256) == 9
    assert validation_points(10**6, 512, 256) == VALIDATION_POINTS and validation_points(10, 8, 4800) == 1
    every = 300 // 9  # every 33 steps, and at the last
    assert [s for s, _ in points] == [k * 32 for k in range(every, 300, every)] + [300 * 32]
    assert points[-1] == (300 * 32, out["train/val_loss"])
    assert out["train/final_loss"] < 0.05
    assert out["train/val_loss"] > 0.8
    assert out["train/val_loss"] > min(v for _, v in points)  # it went up again: the model overfits
    again = cls(cls.Config(), (2, 4), 2, "mlp_sieve", seed=0)
    assert again.fit(train, budget)["train/final_loss"] == out["train/final_loss"]
    assert m.validation_loss(*m.normalised(held_out), 32, "float32") == pytest.approx(out["train/val_loss"])

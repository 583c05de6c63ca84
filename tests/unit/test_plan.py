"""``harness plan``: each cell's measured costs scaled to its budget, sampler variants sharing a training."""

import dataclasses

import pytest

from harness.api import ScoringCost
from harness.cli import main
from harness.plan import CellCost, _two_point, measure, table
from harness.protocol import expand
from harness.registry import SUITES


def test_two_timed_sizes_separate_the_fixed_cost_from_the_cost_per_unit():
    assert _two_point(lambda n: 5.0 + 2.0 * n, 1, 3) == pytest.approx((5.0, 2.0))
    assert _two_point(lambda n: 4.0, 1, 3) == (4.0, 0.0)  # no growth: all of it fixed
    assert _two_point(lambda n: 10.0 - n, 1, 3)[1] == 0.0  # noise that shrinks it: never negative


def test_a_cell_s_costs_scale_to_its_budget_and_its_seeds():
    c = CellCost("mse", "mlp_sieve", "default", seeds=3, steps=1000, step_s=0.01, setup_s=2.0, evaluations=3,
                 n_eval=100, rollout_s=0.5, eval_fixed_s=4.0)
    assert c.train_s == pytest.approx(3 * (2.0 + 10.0))
    assert c.eval_s == pytest.approx(3 * 3 * (4.0 + 50.0))
    text = table([c], workers=2)
    assert "| mse | mlp_sieve | default | 3 | 1000 | 10.0 |" in text
    assert f"**{c.total_s / 3600:.2f}**" in text and "on 2 cores" in text


def test_a_final_evaluation_s_scoring_and_a_dataset_s_once_cost_join_the_plan():
    """The kitchen's exact state Wasserstein (minutes a final evaluation) is not in a few timed rollouts: the
    env prices it per final evaluation, and its reference row once for the grid, however many cells share
    it."""
    row = "the exact reference row of d (f): 5 draws of 100 demonstrations, once per dataset"
    sc = ScoringCost(1800.0, 2 * 1800.0, "the exact state Wasserstein", row, "from 3 cached draws")
    cells = [CellCost("mse", "mlp_sieve", "default", seeds=3, steps=1000, step_s=0.01, setup_s=2.0,
                      evaluations=5, n_eval=100, rollout_s=0.5, eval_fixed_s=4.0, scoring=sc),
             CellCost("diffusion_x", "mlp_sieve", "default", seeds=3, steps=0, step_s=0.0, setup_s=0.0,
                      evaluations=5, n_eval=100, rollout_s=1.0, eval_fixed_s=4.0, scoring=sc)]
    plain = dataclasses.replace(cells[0], scoring=None)
    assert cells[0].eval_s == pytest.approx(plain.eval_s + 3 * 1800.0)  # each seed's final evaluation
    text = table(cells, workers=2)
    assert text.count(f"| {row} |") == 1 and "| 1.00 | 1.00 |" in text  # the row's 2 draws left, once
    total = (sum(c.total_s for c in cells) + 3600.0) / 3600
    assert f"**{total:.2f}**" in text and f"About {total / 2:.1f} hours" in text
    assert "about 1,800 s beyond its timed rollouts (from 3 cached draws)" in text
    assert "1.00 core-hours still to go" in text
    done = table([dataclasses.replace(cells[0], scoring=dataclasses.replace(sc, once_s=0.0))], workers=2)
    assert "once per dataset, done." in done
    unknown = ScoringCost(None, None, "the exact state Wasserstein", row, "not measured: no draw cached")
    cell = dataclasses.replace(cells[0], scoring=unknown)
    assert cell.eval_s == plain.eval_s
    text = table([cell], workers=2)
    assert f"| {row} |" not in text and f"**{plain.total_s / 3600:.2f}**" in text
    assert ("Not in the totals: the exact state Wasserstein of each final evaluation, and " + row
            + "; not measured: no draw cached.") in text


def test_the_claw_smoke_plan_times_each_training_once_and_each_sampler_variant():
    jobs = expand(SUITES.get("claw"), "smoke", methods=["mse", "diffusion_bc"], archs=["mlp_sieve"])
    costs = measure(jobs, steps=2, rollouts=1)
    assert [(c.method, c.sampler) for c in costs] == [("mse", "default"), ("diffusion_bc", "default"),
                                                       ("diffusion_bc", "scheme=ddim, steps=10")]
    mse, ddpm, ddim = costs
    assert mse.steps == ddpm.steps == 8 and mse.seeds == 2  # the smoke budget's 8 steps, its 2 seeds
    assert mse.step_s >= 0 and ddpm.setup_s >= 0  # timings (their size is the benchmarks' business)
    assert ddim.steps == 0 and ddim.train_s == 0  # trained with the row above
    assert all(c.evaluations == 1 and c.n_eval == 64 for c in costs)


def test_methods_that_share_a_training_are_each_evaluated_at_their_own_cost():
    """Diffusion-KDE's default sampler is Diffusion BC's model with 100 samples per action: its own row."""
    jobs = expand(SUITES.get("claw"), "smoke", methods=["diffusion_bc", "diffusion_kde"], archs=["mlp_sieve"])
    costs = measure(jobs, steps=1, rollouts=1)
    assert sorted((c.method, c.sampler) for c in costs) == [
        ("diffusion_bc", "default"), ("diffusion_bc", "scheme=ddim, steps=10"), ("diffusion_kde", "default")]
    kde = next(c for c in costs if c.method == "diffusion_kde")
    assert kde.steps == 0 and kde.n_eval == 16 and kde.seeds == 2  # trained with diffusion_bc; its own n_eval


def test_bad_plan_options_exit_with_one_line(capsys):
    assert main(["plan", "--suite", "claw", "--steps", "0"]) == 2
    assert "--steps and --rollouts must be at least 1" in capsys.readouterr().err
    assert main(["plan"]) == 2
    assert "--suite is required; valid suites:" in capsys.readouterr().err
    assert main(["plan", "--suite", "claw", "--out", "/nonexistent/dir/plan.md"]) == 2
    assert "--out: no such directory: /nonexistent/dir" in capsys.readouterr().err


def test_each_task_warms_its_env_up_before_the_timed_rollouts(monkeypatch):
    """An env's first evaluation costs more than its later ones: timed, it read as 0 s per rollout."""
    from envs.claw.env import ClawEnv
    calls = []
    real = ClawEnv.evaluate

    def counted(self, policy, n_eval, *args, **kwargs):
        calls.append(n_eval)
        return real(self, policy, n_eval, *args, **kwargs)

    monkeypatch.setattr(ClawEnv, "evaluate", counted)
    jobs = expand(SUITES.get("claw"), "smoke", methods=["diffusion_bc"], archs=["mlp_sieve"])
    measure(jobs, steps=1, rollouts=2)
    assert calls == [1, 1, 3, 1, 3]  # warm-up, then the two timed sizes; the DDIM variant shares the warm env


@pytest.mark.slow
def test_a_long_transformer_run_is_timed_with_its_compiled_head(monkeypatch):
    """The steps of a run that compiles its head (methods.training.compiles) are timed compiled, over the
    longer fit's steady steps (each fit's compile, a few seconds, is not a step's cost)."""
    from methods import base, training

    monkeypatch.setattr(training, "COMPILE_MIN_STEPS", 8)  # the smoke budget's 8 steps: a long run here
    seen = []
    fit = base.Method.fit

    def recording(self, *args, **kwargs):
        out = fit(self, *args, **kwargs)
        seen.append(out["train/compiled"])
        return out

    monkeypatch.setattr(base.Method, "fit", recording)
    jobs = [dataclasses.replace(j, arch="transformer")
            for j in expand(SUITES.get("claw"), "smoke", methods=["mse"], archs=["mlp_sieve"])]
    (cost,) = measure(jobs, steps=6, rollouts=1)
    assert seen and all(s == 1.0 for s in seen)
    assert 0 < cost.step_s < cost.setup_s  # a step costs less than a fit's compile

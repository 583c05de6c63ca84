"""Claim verdicts come from the statistics: bootstrap intervals checked against scipy and a hand case, and a
verdict that flips from reproduced to inconclusive when the seeds disagree."""

import numpy as np
import pytest
from scipy import stats

from harness.report.claims import (
    Samples,
    bootstrap_means,
    combine,
    decide,
    interval,
    iqm,
    probability_of_improvement,
)
from harness.specs import CellRef, Compare

A, B = CellRef("diffusion_x", "mlp_sieve"), CellRef("mse", "mlp_sieve")


def test_one_seed_of_rollouts_gives_the_plain_percentile_bootstrap_of_the_mean():
    rng = np.random.default_rng(0)
    x = (rng.random(100) < 0.3).astype(float)  # 100 rollouts of a 0/1 score
    ours = interval(bootstrap_means(Samples([x], True), np.random.default_rng(1), 4000))
    ref = stats.bootstrap((x,), np.mean, confidence_level=0.95, method="percentile", n_resamples=4000,
                          random_state=np.random.default_rng(1)).confidence_interval
    assert ours == pytest.approx((ref.low, ref.high), abs=0.015)
    assert (interval(bootstrap_means(Samples([np.full(50, 0.4)], True), np.random.default_rng(0)))
            == pytest.approx((0.4, 0.4)))


def test_hand_computed_statistics():
    a, b = Samples([np.array([1.0, 0.0])], True), Samples([np.array([0.0, 0.0])], True)
    assert probability_of_improvement(a, b) == 0.75  # (2 wins + 2 ties / 2) of 4 pairs
    assert probability_of_improvement(a, b, higher=False) == 0.25
    # the middle half
    assert iqm(Samples([np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])], True)) == 3.5
    # two seeds of per-run values: the bootstrap means are the means of seed pairs drawn with replacement
    means = bootstrap_means(Samples([np.array([1.0]), np.array([3.0])], False), np.random.default_rng(0), 400)
    assert set(np.round(means, 9)) == {1.0, 2.0, 3.0}


def test_the_verdict_flips_to_inconclusive_when_the_seeds_disagree():
    def per_run(values):
        return Samples([np.array([v]) for v in values], False)

    c = Compare(A, B, "tasks_ge_4")
    agree = decide(c, per_run([0.80, 0.82, 0.79]), per_run([0.50, 0.52, 0.49]), seed=0)
    assert agree.verdict == "holds" and agree.diff_ci[0] > 0
    assert combine([agree], []) == "reproduced"
    disagree = decide(c, per_run([0.95, 0.20, 0.85]), per_run([0.50, 0.52, 0.49]), seed=0)
    assert disagree.verdict == "inconclusive" and disagree.diff_ci[0] < 0 < disagree.diff_ci[1]
    assert combine([disagree], []) == "inconclusive"
    worse = decide(c, per_run([0.30, 0.31, 0.29]), per_run([0.50, 0.52, 0.49]), seed=0)
    assert worse.verdict == "fails" and combine([agree, worse], []) == "not reproduced"
    # lower is better: the same numbers the other way round
    assert decide(Compare(A, B, "state_wasserstein", "lower"), per_run([0.3, 0.31, 0.29]),
                  per_run([0.5, 0.52, 0.49]), seed=0).verdict == "holds"
    # one seed of a per-run metric has no interval
    assert decide(c, per_run([0.9]), per_run([0.1]), seed=0).verdict == "inconclusive"


def test_missing_cells_and_any_of():
    c = Compare(A, B, "coverage")
    missing = decide(c, None, Samples([np.array([0.1])], False), seed=0)
    assert missing.verdict == "not run" and "diffusion_x on mlp_sieve" in missing.why
    assert combine([missing], []) == "not run"
    holds = decide(c, Samples([np.array([0.9]), np.array([0.91])], False),
                   Samples([np.array([0.1]), np.array([0.12])], False), seed=0)
    fails = decide(c, Samples([np.array([0.1]), np.array([0.12])], False),
                   Samples([np.array([0.9]), np.array([0.91])], False), seed=0)
    assert combine([holds, missing], []) == "reproduced (1 of 2 comparisons not run)"
    assert combine([holds], [fails, holds]) == "reproduced"
    assert combine([holds], [fails, fails]) == "not reproduced"


def test_the_kitchen_gives_tasks_per_rollout_from_its_stored_rollouts(tmp_path):
    import json

    from envs.kitchen.env import KitchenEnv

    (tmp_path / "rollouts.json").write_text(json.dumps({"rollouts": [
        {"seed": 0,
         "completed": [["microwave", 40], ["kettle", 90], ["light switch", 150], ["slide cabinet", 200]]},
        {"seed": 1, "completed": [["kettle", 60]]}, {"seed": 2, "completed": []}]}))
    out = KitchenEnv().per_rollout(lambda name: tmp_path / name if (tmp_path / name).exists() else None)
    assert list(out["tasks_mean"]) == [4, 1, 0] and list(out["tasks_ge_4"]) == [1, 0, 0]
    assert list(out["tasks_ge_1"]) == [1, 1, 0]
    assert KitchenEnv().per_rollout(lambda name: None) == {}


def test_a_ratio_comparison_holds_inside_its_range_and_fails_outside_it():
    calls = np.random.default_rng(0)
    diffusion = Samples([20.0 + calls.normal(0, 0.5, 200)], True)  # 200 timed calls of about 20 ms
    mse = Samples([1.0 + calls.normal(0, 0.02, 200)], True)  # and of about 1 ms: a ratio of 20
    c = Compare(A, B, "sampling_ms_mean", ratio=(10.0, 50.0))
    d = decide(c, diffusion, mse, seed=0)
    assert d.verdict == "holds" and 19.5 < d.diff_ci[0] < 20 < d.diff_ci[1] < 20.5
    assert (decide(Compare(A, B, "sampling_ms_mean", ratio=(30.0, 50.0)), diffusion, mse, seed=0).verdict
            == "fails")
    # an interval across the range's edge is inconclusive
    edge = Samples([np.array([5.0, 15.0, 10.0, 10.0])], True)
    assert decide(c, edge, Samples([np.array([1.0, 1.0])], True), seed=0).verdict == "inconclusive"


def test_an_any_of_group_holds_when_one_option_holds_and_fails_when_all_fail():
    from harness.report.claims import GroupDecision

    def per_run(values):
        return Samples([np.array([v]) for v in values], False)

    better, worse = per_run([0.9, 0.92, 0.91]), per_run([0.2, 0.21, 0.19])
    holds = decide(Compare(A, B, "mode_coverage"), better, worse, seed=0)
    fails = decide(Compare(A, B, "valid_share"), worse, better, seed=0)
    missing = decide(Compare(A, B, "valid_share"), None, better, seed=0)
    assert (holds.verdict, fails.verdict, missing.verdict) == ("holds", "fails", "not run")
    assert GroupDecision([fails, holds]).verdict == "holds"
    assert GroupDecision([fails, fails]).verdict == "fails"
    assert GroupDecision([missing, fails]).verdict == "fails"
    assert GroupDecision([missing]).verdict == "not run"
    assert combine([GroupDecision([fails, holds]), holds], []) == "reproduced"
    assert combine([GroupDecision([fails, fails]), holds], []) == "not reproduced"


def test_a_table_cells_interval_draws_the_rollouts_where_the_env_keeps_them():
    from harness.report.grid import metric_cell
    from harness.tracking import RunRecord

    # three seeds that agree exactly on the mean (0.5) of 100 rollouts scored 0 or 1
    scores = {f"r{i}": np.tile([0.0, 1.0], 50) for i in range(3)}
    runs = [RunRecord(rid, "kitchen", "FINISHED", {}, {"tasks_ge_4": 0.5}, {"seed": str(i)})
            for i, rid in enumerate(scores)]

    class Ctx:
        def per_rollout(self, run):
            return {"tasks_ge_4": scores[run.run_id]}

    over_seeds = metric_cell(runs, "tasks_ge_4")
    assert over_seeds.ci == (0.5, 0.5)  # the seeds alone cannot tell the rollouts' spread
    lo, hi = metric_cell(runs, "tasks_ge_4", Ctx()).ci
    # the mean of 300 rollouts of a fair coin: SE 0.029, so a 95% interval of about 0.5 +- 0.057
    assert 0.43 < lo < 0.46 and 0.54 < hi < 0.57
    assert metric_cell(runs, "tasks_ge_4", Ctx()).ci == (lo, hi)  # seeded by the runs
    # a metric the rollouts do not hold falls back to the seeds
    assert metric_cell(runs, "state_wasserstein", Ctx()).ci is None

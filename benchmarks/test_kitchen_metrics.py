"""Cost of the kitchen metrics of one evaluation, density/coverage against ``prdc``, and the error of
the state-Wasserstein subsample protocol against the exact EMD at the largest exact size here.

Reference: the full scripted demonstration set (566 demonstrations, ~130,000 states; built on first
use, ~3 minutes). Rollouts: the states of a real evaluation when ``HARNESS_BENCH_ROLLOUTS`` names a
run's ``rollouts.npz``; otherwise a stand-in of 100 demonstrations padded to 280 steps with their
last state and perturbed by Gaussian noise (0.05 of each feature's deviation).

    .venv/bin/python -m pytest benchmarks/test_kitchen_metrics.py --benchmark-only -m ''
"""

import os

import numpy as np
import pytest

from envs.kitchen.tasks import EPISODE_STEPS, STATE_DIM

PRDC_REAL, PRDC_FAKE = 20_000, 4_300  # prdc's real x real matrix: 3.2 GB (float64), 7 GB at its peak
EXACT_SIZE = 8_000  # exact EMD 8000 x 8000: about 60 s and 3 GB here


@pytest.fixture(scope="module")
def demos():
    from envs.kitchen import dataset as kd

    data, _ = kd.scripted(kd.DEFAULT_DEMOS, kd.DEFAULT_SEED)
    return data


@pytest.fixture(scope="module")
def evaluation(demos):
    """(states (n, 280, 30), completions) of one 100-rollout evaluation (real, or the stand-in)."""
    from envs.kitchen.scoring import demo_completions

    path = os.environ.get("HARNESS_BENCH_ROLLOUTS", "")
    if path:
        import json
        from pathlib import Path

        with np.load(path) as z:
            states = z["states"][:, :EPISODE_STEPS]
        log = json.loads((Path(path).parent / "rollouts.json").read_text())
        return states, [[(t, s) for t, s in r["completed"]] for r in log["rollouts"]]
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(demos.lengths), 100, replace=False))
    sd = demos.states.std(0)
    out = []
    for i in idx:
        s, _ = demos.episode(int(i))
        s = np.concatenate([s, np.repeat(s[-1:], EPISODE_STEPS - len(s), axis=0)])
        out.append(s + rng.normal(size=s.shape) * 0.05 * sd)
    return np.stack(out), demo_completions(demos, idx)


@pytest.mark.slow
def test_kitchen_metrics_of_one_evaluation(benchmark, demos, evaluation):
    """Every score of one evaluation, with the demonstrations' k-NN radii computed inside (cold)."""
    from envs.kitchen.scoring import Reference, score

    states, completions = evaluation
    result = benchmark.pedantic(lambda: score(states, completions, Reference(demos)), rounds=1, iterations=1)
    benchmark.extra_info.update({k: v for k, v in result.items() if "seconds" in k})
    benchmark.extra_info.update(n_fake=int(states.shape[0] * states.shape[1]), n_real=len(demos.states))


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["prdc", "harness"])
def test_density_coverage_against_prdc(benchmark, demos, evaluation, impl):
    """Both on the largest size prdc handles here; the values are equal (the summary checks)."""
    rng = np.random.default_rng(1)
    real = demos.states[rng.choice(len(demos.states), PRDC_REAL, replace=False)]
    fake_all = evaluation[0].reshape(-1, STATE_DIM)
    fake = fake_all[rng.choice(len(fake_all), PRDC_FAKE, replace=False)]
    if impl == "prdc":
        import prdc

        def run():
            out = prdc.compute_prdc(real, fake, nearest_k=10)
            return out["density"], out["coverage"]
    else:
        from harness.metrics import density_coverage

        def run():
            return density_coverage(real, fake, k=10)
    d, c = benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(density=float(d), coverage=float(c), n_real=PRDC_REAL, n_fake=PRDC_FAKE)


@pytest.mark.slow
def test_state_wasserstein_protocol_error(benchmark, demos, evaluation):
    """The protocol (5 x exact EMD on 2000-point subsamples) against the exact EMD of 8000 x 8000 points."""
    from harness.metrics import state_wasserstein, wasserstein_points

    rng = np.random.default_rng(2)
    fake_all = evaluation[0].reshape(-1, STATE_DIM)
    x = fake_all[rng.choice(len(fake_all), EXACT_SIZE, replace=False)]
    y = demos.states[rng.choice(len(demos.states), EXACT_SIZE, replace=False)]
    exact = benchmark.pedantic(wasserstein_points, args=(x, y), rounds=1, iterations=1)
    est = state_wasserstein(x, y, protocol="subsample")
    benchmark.extra_info.update(exact=exact, protocol=est.value, protocol_sd=est.sd,
                                relative_error=(est.value - exact) / exact, size=EXACT_SIZE)


@pytest.mark.slow
def test_state_wasserstein_exact_at_full_size(benchmark, demos, evaluation):
    """The exact state W of one evaluation (28,000 rollout states against every demonstration state) by column
    generation, with its certificate: seconds, rounds, candidate pairs and the certified gap."""
    from harness.metrics.transport import emd_column_generation

    x = evaluation[0].reshape(-1, STATE_DIM).astype(np.float64)
    cert = benchmark.pedantic(emd_column_generation, args=(x, demos.states.astype(np.float64)), rounds=1,
                              iterations=1)
    assert cert.gap <= 1e-6 * cert.upper
    benchmark.extra_info.update(value=cert.upper, gap=cert.gap, rounds=cert.rounds, pairs=cert.pairs,
                                seconds=cert.seconds, size=(len(x), len(demos.states)))

"""Wall time of 100 kitchen rollouts (280 steps) with diffusion_bc (T=50, mlp_sieve) against a zero policy.

Both policies step the same 100 environments from the same reset seeds, in-process (one
simulator, a slot per episode) and in 2 worker processes. The policy's share of the wall
time is (diffusion - zero) / diffusion within one stepping mode, printed in the summary.
The model is untrained (its cost does not depend on the weights); torch uses every core.

    .venv/bin/python -m pytest benchmarks/test_kitchen_rollouts.py --benchmark-only -m ''
"""

import numpy as np
import pytest

N_ROLLOUTS = 100


@pytest.fixture(scope="module")
def diffusion_policy():
    from harness.job import BoundPolicy
    from harness.registry import METHODS

    cls = METHODS.get("diffusion_bc")
    method = cls(cls.Config(), (2, 30), 9, "mlp_sieve", seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(256, 9)).astype(np.float32)
    method.prepare(acts)
    policy = BoundPolicy(method, {})
    return lambda obs, k: policy.sample(obs, n=1, seed=k)[:, 0]


@pytest.mark.slow
@pytest.mark.parametrize("workers", [0, 2], ids=["in-process", "2-processes"])
@pytest.mark.parametrize("policy", ["zero", "diffusion_bc"])
def test_kitchen_rollouts(benchmark, diffusion_policy, policy, workers):
    from envs.kitchen.rollout import rollout

    act = diffusion_policy if policy == "diffusion_bc" else (lambda obs, k: np.zeros((len(obs), 9)))
    result = benchmark.pedantic(rollout, args=(act, N_ROLLOUTS), kwargs={"workers": workers}, rounds=1,
                                iterations=1)
    benchmark.extra_info.update(result.seconds)
    assert result.states.shape == (N_ROLLOUTS, 281, 30)

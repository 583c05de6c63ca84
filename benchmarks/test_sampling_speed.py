"""Sampling time per action at batch 1 on the CPU, every method on mlp_sieve.

The kitchen's shapes: a 30-d observation (history 2), a 9-d action; T=50, M=8, 100 KDE
samples, and the paper's EBM inference settings. The environment is not involved; the
weights are untrained (timing does not depend on them).

    .venv/bin/python -m pytest benchmarks --benchmark-only
"""

import numpy as np
import pytest

from harness.registry import METHODS

OBS_SHAPE, ACTION_DIM = (2, 30), 9
SAMPLERS = {"diffusion_x": {"M": 8}, "diffusion_kde": {"kde_samples": 100}, "diffusion_cfg": {"w": 4.0}}


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.mark.parametrize("name", METHODS.names())
def test_sampling_time_per_action(benchmark, name):
    cls = METHODS.get(name)
    method = cls(cls.Config(), OBS_SHAPE, ACTION_DIM, "mlp_sieve", seed=0)
    rng = np.random.default_rng(0)
    acts = rng.normal(size=(256, ACTION_DIM)).astype(np.float32)
    method.prepare((acts - acts.mean(0)) / acts.std(0))  # K-Means centres, bins, EBM bounds
    obs = rng.normal(size=(1, *OBS_SHAPE)).astype(np.float32)
    sampler = SAMPLERS.get(name)
    out = benchmark.pedantic(method.sample, args=(obs,), kwargs={"n": 1, "seed": 0, "sampler": sampler},
                             rounds=5 if name.startswith("ebm") or name == "diffusion_kde" else 20,
                             warmup_rounds=1)
    assert out.shape == (1, 1, ACTION_DIM)


@pytest.mark.parametrize("batch", [1, 100])
@pytest.mark.parametrize("path", ["fast", "previous"])
def test_diffusion_sampler_fast_against_previous(benchmark, path, batch):
    """diffusion_bc (T = 50, mlp_sieve) per call at batch 1 (one action) and 100 (a kitchen rollout step):
    the fast inference path against the sampler before it (tests/diffusion_reference.py), one run."""
    from tests.diffusion_reference import reference_sample

    cls = METHODS.get("diffusion_bc")
    method = cls(cls.Config(), OBS_SHAPE, ACTION_DIM, "mlp_sieve", seed=0)
    method.net.eval()
    obs = np.random.default_rng(0).normal(size=(batch, *OBS_SHAPE)).astype(np.float32)
    sample = method.sample if path == "fast" else (lambda o, **kw: reference_sample(method, o, **kw))
    out = benchmark.pedantic(sample, args=(obs,), kwargs={"n": 1, "seed": 0}, rounds=20 if batch == 1 else 5,
                             warmup_rounds=2)
    assert out.shape == (batch, 1, ACTION_DIM)

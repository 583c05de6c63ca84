"""The fast inference path samples what the plain algorithm samples, for the same seed."""

import numpy as np
import pytest
import torch

from harness.registry import METHODS
from tests.diffusion_reference import reference_sample


def trained_like(name, arch, seed=0):
    """A diffusion model with non-trivial normalisation statistics (as after training), in eval mode."""
    torch.manual_seed(seed)
    cls = METHODS.get(name)
    m = cls(cls.Config(), (2, 30), 9, arch, seed=0)
    for module in m.net.modules():
        if isinstance(module, torch.nn.BatchNorm1d):
            module.running_mean.normal_(0, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            module.weight.data.uniform_(0.5, 1.5)
            module.bias.data.normal_(0, 0.1)
    m.act_mean, m.act_std = torch.randn(9) * 0.1, torch.rand(9) + 0.5
    m.obs_mean, m.obs_std = torch.zeros(30), torch.ones(30)
    m.net.eval()
    return m


@pytest.mark.parametrize(("name", "arch", "sampler"), [
    ("diffusion_bc", "mlp_sieve", {}),
    ("diffusion_bc", "mlp_sieve", {"variance": "posterior"}),
    ("diffusion_x", "mlp_sieve", {"M": 8}),
    ("diffusion_cfg", "mlp_sieve", {"w": 4.0}),
    ("diffusion_bc", "basic_mlp", {}),
    ("diffusion_bc", "transformer", {}),
])
def test_fast_path_gives_the_plain_algorithms_samples(name, arch, sampler):
    m = trained_like(name, arch)
    obs = np.random.default_rng(1).normal(size=(5, 2, 30)).astype(np.float32)
    fast = m.sample(obs, n=3, seed=7, sampler=sampler)
    plain = reference_sample(m, obs, n=3, seed=7, sampler=sampler)
    np.testing.assert_allclose(fast, plain, atol=2e-5, rtol=0)
    assert not np.allclose(fast, m.sample(obs, n=3, seed=8, sampler=sampler))  # the seed matters


def test_the_folded_head_is_rebuilt_when_the_weights_change():
    m = trained_like("diffusion_bc", "mlp_sieve")
    obs = np.zeros((2, 2, 30), dtype=np.float32)
    before = m.sample(obs, seed=0)
    with torch.no_grad():
        m.net.out.bias.add_(1.0)  # as an optimiser step would, in place
        m.net.norms[0].running_mean.add_(0.3)
    after = m.sample(obs, seed=0)
    np.testing.assert_allclose(after, reference_sample(m, obs, seed=0), atol=2e-5, rtol=0)
    assert np.abs(after - before).max() > 0.1

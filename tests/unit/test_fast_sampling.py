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
    ("diffusion_bc", "mlp_sieve", {"steps": 10}),
    ("diffusion_x", "mlp_sieve", {"steps": 20, "M": 4, "variance": "posterior"}),
    ("diffusion_bc", "transformer", {"steps": 7}),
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


@pytest.mark.parametrize("sampler", [{}, {"M": 8}, {"steps": 10, "variance": "posterior"}])
def test_the_onnx_runtime_graph_gives_the_eager_loops_samples(sampler, monkeypatch):
    """The MLP sieve's chain as one ONNX Runtime graph (the default on the CPU) against the eager loop."""
    m = trained_like("diffusion_bc", "mlp_sieve")
    obs = np.random.default_rng(2).normal(size=(4, 2, 30)).astype(np.float32)
    fast = m.sample(obs, n=5, seed=3, sampler=sampler)
    assert m.denoiser().__dict__.get("_graphs"), "the ONNX Runtime path was not taken"
    monkeypatch.setenv("HARNESS_ONNX", "0")
    eager = m.sample(obs, n=5, seed=3, sampler=sampler)
    np.testing.assert_allclose(fast, eager, atol=2e-5, rtol=0)
    assert np.abs(fast).max() > 0.1


def test_small_calls_run_on_one_onnx_thread_and_large_ones_on_torchs_with_the_same_samples(monkeypatch):
    from methods import onnx_sampler

    m = trained_like("diffusion_bc", "mlp_sieve")
    obs = np.random.default_rng(4).normal(size=(40, 2, 30)).astype(np.float32)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 2)
    big = m.sample(obs, n=1, seed=5)  # 40 rows: above SINGLE_THREAD_ROWS, two threads
    (graph,) = m.denoiser().__dict__["_graphs"].values()
    assert set(graph._sessions) == {2}
    monkeypatch.setattr(onnx_sampler, "SINGLE_THREAD_ROWS", 64)
    small = m.sample(obs, n=1, seed=5)
    assert set(graph._sessions) == {1, 2}
    assert graph.session(1).get_session_options().intra_op_num_threads == 1
    np.testing.assert_allclose(small, big, atol=2e-5, rtol=0)


def test_respaced_steps_keep_the_models_schedule_at_the_kept_taus():
    from methods.diffusion import DiffusionConfig, Schedule

    s = Schedule(DiffusionConfig())
    assert s.plan(0, 0, "beta") == s.plan(50, 0, "beta")
    plan = s.plan(10, 2, "beta")
    assert [step[0] for step in plan] == [50, 45, 39, 34, 28, 23, 17, 12, 6, 1, 1, 1]
    assert plan[-1][3] == plan[-3][3] == 0.0 and all(step[3] > 0 for step in plan[:-3])
    # the respaced chain's alpha_bar at each kept tau is the model's
    prod, kept = 1.0, {}
    for tau, eps_coef, inv_sqrt_alpha, _ in reversed(plan[:10]):
        prod /= inv_sqrt_alpha ** 2
        kept[tau] = prod
    for tau, value in kept.items():
        assert value == pytest.approx(float(s.alpha_bar[tau]), rel=1e-5)
    with pytest.raises(ValueError, match="1..50"):
        s.plan(51, 0, "beta")

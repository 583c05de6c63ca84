"""Sampling time per action at batch 1 on the CPU, every method on mlp_sieve.

The kitchen's shapes: a 30-d observation (history 2), a 9-d action; T=50, M=8, 100 KDE
samples, and the paper's EBM inference settings. The environment is not involved; the
weights are untrained (timing does not depend on them).

    .venv/bin/python -m pytest benchmarks --benchmark-only
"""

from pathlib import Path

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


#: the official code's directory (microsoft/Imitating-Human-Behaviour-w-Diffusion, its ``code/``, holding
#: ``models.py``): read from a checkout the user gives, never copied into this project
OFFICIAL_ENV = "HARNESS_OFFICIAL_CODE"


def official_sampler(batch: int):
    """The official code's Model_Cond_Diffusion with its fc network (MLP sieve: history 2 of 30-d states,
    embeddings 128, hidden 512, T = 50, no guidance), in eval mode: ``sample(obs)`` -> actions."""
    import importlib.util
    import os

    import torch

    code = os.environ.get(OFFICIAL_ENV, "")
    path = Path(code) / "models.py"
    if not code or not path.is_file():
        pytest.skip(f"set {OFFICIAL_ENV} to the official repository's code/ directory (with models.py) "
                    "to time its sampler beside this project's")
    spec = importlib.util.spec_from_file_location("official_models", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    x_dim = OBS_SHAPE[0] * OBS_SHAPE[1]
    net = mod.Model_mlp_diff_embed(x_dim, 512, ACTION_DIM, embed_dim=128, net_type="fc", use_prev=True)
    model = mod.Model_Cond_Diffusion(net, betas=(1e-4, 0.02), n_T=50, device="cpu", x_dim=x_dim,
                                     y_dim=ACTION_DIM, drop_prob=0.0, guide_w=0.0).eval()

    def sample(obs: np.ndarray, n: int = 1, seed: int = 0) -> np.ndarray:
        torch.manual_seed(seed)
        with torch.no_grad():
            return model.sample(torch.from_numpy(obs.reshape(len(obs), -1))).numpy()[:, None]

    return sample


def arithmetic_floor(method, batch: int):
    """The sampler's products alone, T times, with numpy's BLAS on the folded weights (at batch 1 as
    matrix-vector products): the head's arithmetic with no elementwise work, no framework, no noise."""
    den = method.denoiser()
    weights = [w.numpy() for w in (torch_cat([den.raw_w, den.a1_w]), den.l1_w, *den.h_w)]
    rng = np.random.default_rng(0)
    shape = (lambda k: (k,)) if batch == 1 else (lambda k: (batch, k))
    inputs = [rng.normal(size=shape(w.shape[0])).astype(np.float32) for w in weights]
    mats = [np.ascontiguousarray(w.T) if batch == 1 else w for w in weights]

    def run(obs, n: int = 1, seed: int = 0) -> np.ndarray:
        for _ in range(method.schedule.T):
            for w, x in zip(mats, inputs, strict=True):
                w @ x if batch == 1 else x @ w
        return np.zeros((batch, 1, ACTION_DIM), np.float32)

    return run


def torch_cat(tensors):
    import torch

    return torch.cat(tensors, dim=1)


@pytest.mark.parametrize("batch", [1, 100])
@pytest.mark.parametrize("path", ["fast", "eager", "previous", "official", "floor"])
def test_diffusion_sampler_fast_against_previous(benchmark, path, batch, monkeypatch):
    """diffusion_bc (T = 50, mlp_sieve) per call at batch 1 (one action) and 100 (a kitchen rollout step):
    the fast inference path (one ONNX Runtime graph) against the same folded head run eagerly by PyTorch
    (``HARNESS_ONNX=0``), the sampler before both (tests/diffusion_reference.py), where a checkout of it is
    given (``HARNESS_OFFICIAL_CODE``) the official code's sampler, and the arithmetic floor, in one run."""
    from tests.diffusion_reference import reference_sample

    cls = METHODS.get("diffusion_bc")
    method = cls(cls.Config(), OBS_SHAPE, ACTION_DIM, "mlp_sieve", seed=0)
    method.net.eval()
    obs = np.random.default_rng(0).normal(size=(batch, *OBS_SHAPE)).astype(np.float32)
    if path == "eager":
        monkeypatch.setenv("HARNESS_ONNX", "0")
    if path == "official":
        sample = official_sampler(batch)
    elif path == "floor":
        sample = arithmetic_floor(method, batch)
    else:
        sample = (lambda o, **kw: reference_sample(method, o, **kw)) if path == "previous" else method.sample
    out = benchmark.pedantic(sample, args=(obs,), kwargs={"n": 1, "seed": 0}, rounds=20 if batch == 1 else 5,
                             warmup_rounds=2)
    assert out.shape == (batch, 1, ACTION_DIM)

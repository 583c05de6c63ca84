"""Every registered method, on every architecture: a 2-step fit, sample shapes, save/load."""

import numpy as np
import pytest

from harness.api import Dataset
from harness.registry import METHODS
from harness.specs import Budget
from methods.nets import ARCHS

OBS = {"image": (3, 32, 32), "vector": (30,)}


def tiny_data(kind: str, n: int = 64, act_dim: int = 2) -> Dataset:
    rng = np.random.default_rng(0)
    shape = OBS[kind]
    obs = rng.integers(0, 255, size=(n, *shape), dtype=np.uint8) if kind == "image" else \
        rng.normal(size=(n, *shape)).astype(np.float32)
    return Dataset("tiny", obs, rng.normal(size=(n, act_dim)).astype(np.float32), "tiny")


CASES = [(m, a, k) for m in METHODS.names() for a in ARCHS for k in OBS]
#: the EBMs with a smaller inference population and shorter chains than their defaults: the same contract, a
#: fraction of the time
SMALL = {"ebm_dfo": {"inference_samples": 256},
         "ebm_langevin": {"counter_examples": 8, "mcmc_steps": 10, "extra_sampling_steps": 10}}


def config(name: str):
    cls = METHODS.get(name)
    return cls.Config(**SMALL.get(name, {}))


@pytest.mark.parametrize(("name", "arch", "kind"), CASES)
def test_fit_sample_save_load(name, arch, kind, tmp_path):
    data = tiny_data(kind, act_dim=3)
    cls = METHODS.get(name)
    m = cls(config(name), OBS[kind], 3, arch, seed=0)
    summary = m.fit(data, Budget(name="smoke", epochs=1, batch_size=16, lr=1e-3, max_steps=2))
    assert summary["train/steps"] == 2 and np.isfinite(summary["train/final_loss"])
    out = m.sample(data.obs[:4], n=5, seed=7)
    assert out.shape == (4, 5, 3) and np.isfinite(out).all()
    m.save(tmp_path / "m.pt")
    loaded = cls.load(tmp_path / "m.pt")
    np.testing.assert_array_equal(loaded.sample(data.obs[:4], n=5, seed=7), out)


@pytest.mark.parametrize("name", METHODS.names())
def test_same_seed_same_numbers(name):
    data = tiny_data("vector")
    cls = METHODS.get(name)
    runs = []
    for _ in range(2):
        m = cls(config(name), OBS["vector"], 2, "mlp_sieve", seed=3)
        m.fit(data, Budget(name="smoke", epochs=1, batch_size=16, lr=1e-3, max_steps=3))
        runs.append(m.sample(data.obs[:2], n=4, seed=1))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name", METHODS.names())
def test_every_method_has_a_documented_frozen_config(name):
    import dataclasses

    cls = METHODS.get(name)
    assert dataclasses.is_dataclass(cls.Config) and cls.Config.__dataclass_params__.frozen
    for f in dataclasses.fields(cls.Config):
        assert f.metadata.get("help"), f"{name}.{f.name} has no help text"
    assert (cls.__doc__ or "").strip(), f"{name} has no docstring (harness list shows it)"


@pytest.mark.parametrize("arch", ["mlp_sieve", "transformer"])
@pytest.mark.parametrize("name", ["diffusion_bc", "diffusion_x", "ebm_dfo"])
def test_the_observation_is_encoded_once_per_call(name, arch):
    """Only the head runs T (or thousands of candidate) times; the encoder runs once."""
    cls = METHODS.get(name)
    cfg = cls.Config(inference_samples=64) if name == "ebm_dfo" else cls.Config()
    m = cls(cfg, OBS["image"], 2, arch, seed=0)
    m.prepare(np.random.default_rng(0).normal(size=(32, 2)).astype(np.float32))
    calls = []
    m.net.obs_encoder.register_forward_hook(lambda *a: calls.append(1))
    m.sample(tiny_data("image").obs[:3], n=4, seed=0)
    assert len(calls) == 1


@pytest.mark.parametrize("arch", ["mlp_sieve", "transformer"])
def test_dfo_inference_runs_the_head_in_chunks_of_whole_observations(arch, monkeypatch):
    """A kitchen evaluation scores 100 observations x 16,000 candidates: the head sees at most
    INFERENCE_ROWS of those rows at a time, and the chunked energies are the whole batch's."""
    import torch

    import methods.ebm_dfo as dfo

    cls = METHODS.get("ebm_dfo")
    m = cls(cls.Config(inference_samples=50), OBS["vector"], 3, arch, seed=0)
    m.prepare(np.random.default_rng(0).normal(size=(32, 3)).astype(np.float32))
    m.net.eval()
    obs = tiny_data("vector", n=7).obs
    with torch.no_grad():
        ctx = m.net.encode(torch.as_tensor(obs))
        cands = m.uniform((7, 50), torch.Generator().manual_seed(0))
        whole = m.energies(ctx, cands)
        rows = []
        head = m.net.head
        monkeypatch.setattr(m.net, "head", lambda c, a, *r, **k: rows.append(len(a)) or head(c, a, *r, **k))
        chunked = m.energies(ctx, cands, max_rows=120)  # 2 observations' candidates per chunk
    assert rows == [100, 100, 100, 50]
    torch.testing.assert_close(chunked, whole, rtol=1e-5, atol=1e-6)
    monkeypatch.setattr(dfo, "INFERENCE_ROWS", 120)
    rows.clear()
    out = m.sample(obs, n=2, seed=0)
    assert out.shape == (7, 2, 3) and max(rows) <= 120 and len(rows) == 4 * (m.config.iterations + 1)


def test_history_observations_are_encoded_per_step():
    from methods.nets import Network

    for arch in ("basic_mlp", "mlp_sieve", "transformer"):
        net = Network(arch, (2, 30), out_dim=9, action_dim=9, timestep=True, n_timesteps=50)
        import torch

        obs = torch.randn(5, 2, 30)
        out = net(obs, torch.randn(5, 9), torch.randint(1, 51, (5,)))
        assert out.shape == (5, 9)
        # the older observation matters
        obs2 = obs.clone()
        obs2[:, 0] += 1.0
        torch.manual_seed(0)
        assert not torch.allclose(net(obs2, torch.zeros(5, 9), torch.ones(5, dtype=torch.long)),
                                  net(obs, torch.zeros(5, 9), torch.ones(5, dtype=torch.long)))


def test_resnet18_encoder_is_built_without_downloads_and_loads_torchvision_weights(tmp_path):
    """The in-project ResNet-18 has torchvision's parameter names: a state dict in torchvision's layout (with
    its classifier) loads into it; a file of another layout is refused naming it."""
    import torch

    from methods.nets import ResNet18Trunk, make_encoder

    enc = make_encoder("resnet18", (3, 32, 48), 128, history=4)
    assert enc(torch.zeros(2, 4, 3, 32, 48, dtype=torch.uint8)).shape == (2, 128)
    names = set(ResNet18Trunk().state_dict())
    for key in ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
                "layer2.0.downsample.1.weight", "layer4.1.bn2.bias"):
        assert key in names
    # torchvision resnet18's 11,689,512 less its fc (513,000)
    assert sum(v.numel() for k, v in ResNet18Trunk().state_dict().items() if "num_batches" not in k
               and "running" not in k) == 11_176_512
    state = {k: torch.full_like(v, 0.5) if v.is_floating_point() else v
             for k, v in ResNet18Trunk().state_dict().items()}
    state |= {"fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}
    torch.save(state, tmp_path / "r18.pt")
    loaded = make_encoder("resnet18", (3, 32, 48), 128, weights=str(tmp_path / "r18.pt"), history=4)
    assert torch.all(loaded.trunk.conv1.weight == 0.5)
    torch.save({"other.weight": torch.zeros(3)}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="not a torchvision resnet18 state dict"):
        make_encoder("resnet18", (3, 32, 48), 128, weights=str(tmp_path / "bad.pt"), history=4)
    with pytest.raises(FileNotFoundError, match="no such file"):
        make_encoder("resnet18", (3, 32, 48), 128, weights=str(tmp_path / "none.pt"), history=4)
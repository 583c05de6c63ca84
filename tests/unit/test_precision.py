"""bfloat16 autocast trains to the same loss as float32 (tolerance stated below), and only the
forward pass and loss run in bfloat16."""

import numpy as np
import pytest
import torch

from harness.api import Dataset
from harness.registry import METHODS
from harness.specs import Budget

#: the smoothed training loss after 300 steps in bfloat16 lies within this fraction of float32's
TOLERANCE = 0.10


def toy(n: int = 4096) -> Dataset:
    """Actions a fixed nonlinear function of a (2, 6) observation, plus a little noise."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, 2, 6)).astype(np.float32)
    w = rng.normal(size=(12, 3))
    acts = np.tanh(obs.reshape(n, -1) @ w / 3) + 0.05 * rng.normal(size=(n, 3))
    return Dataset("toy", obs, acts.astype(np.float32), "toy")


def curve(method: str, arch: str, precision: str) -> list[float]:
    cls = METHODS.get(method)
    model = cls(cls.Config(), (2, 6), 3, arch, seed=0)
    losses: list[float] = []
    model.fit(toy(), Budget(name="quick", epochs=100, batch_size=256, lr=1e-3, max_steps=300, precision=precision),
              progress=lambda step, total, loss: losses.append(loss))
    return losses


@pytest.mark.parametrize(("method", "arch"), [
    ("mse", "mlp_sieve"), ("diffusion_bc", "mlp_sieve"),
    pytest.param("mse", "transformer", marks=pytest.mark.slow),  # 34 s
])
def test_bfloat16_trains_to_the_float32_loss(method, arch):
    torch.set_num_threads(1)
    fp32, bf16 = curve(method, arch, "float32"), curve(method, arch, "bfloat16")
    assert len(fp32) == len(bf16) == 300
    assert bf16[-1] < 0.6 * bf16[10]  # it learns (a loop-wide autocast left the loss at its start)
    assert abs(bf16[-1] - fp32[-1]) <= TOLERANCE * fp32[-1], (fp32[-1], bf16[-1])
    # and along the way, not only at the end
    for k in (100, 200):
        assert abs(bf16[k] - fp32[k]) <= 2 * TOLERANCE * fp32[k], (k, fp32[k], bf16[k])


def test_network_outputs_stay_float32_under_autocast():
    cls = METHODS.get("diffusion_bc")
    model = cls(cls.Config(), (2, 6), 3, "mlp_sieve", seed=0)
    obs = torch.randn(4, 2, 6)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        out = model.net(obs, torch.randn(4, 3), torch.zeros(4, dtype=torch.long))
    assert out.dtype == torch.float32


def test_an_unknown_precision_names_the_valid_ones():
    with pytest.raises(ValueError, match="precision must be one of float32, bfloat16"):
        Budget(name="quick", precision="float16")


def test_device_choice_resolves_and_a_missing_cuda_is_a_clear_error():
    import torch

    from harness.device import describe_device, resolve_device

    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == "cpu" and describe_device("cpu") == "cpu"
    with pytest.raises(ValueError, match="valid devices: auto, cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            resolve_device("cuda")


def test_a_model_trains_and_samples_on_the_device_it_was_given():
    """Every tensor a method keeps (network, statistics, cluster centres) lives on its device; NumPy in
    and out. On this CPU-only machine the device is the CPU; a CUDA machine runs the same test on cuda."""
    import numpy as np
    import torch

    from harness.api import Dataset
    from harness.device import resolve_device

    device = resolve_device("auto")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(128, 2, 4)).astype(np.float32)
    data = Dataset("toy", obs, np.tanh(obs[:, -1, :2]).astype(np.float32), "fp")
    for name in ("mse", "kmeans_residual", "diffusion_bc"):
        cls = METHODS.get(name)
        m = cls(cls.Config(), (2, 4), 2, "mlp_sieve", seed=0, device=device)
        m.fit(data, Budget(name="smoke", epochs=1, batch_size=32, lr=1e-3), validation=data)
        tensors = [*m.net.parameters(), m.act_mean, m.obs_std,
                   *(v for v in m.extra_state.values() if isinstance(v, torch.Tensor))]
        assert {t.device.type for t in tensors} == {torch.device(device).type}, name
        out = m.sample(obs[:3], n=2, seed=0)
        assert isinstance(out, np.ndarray) and out.shape == (3, 2, 2)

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
    model.fit(toy(),
              Budget(name="quick", epochs=100, batch_size=256, lr=1e-3, max_steps=300, precision=precision),
              progress=lambda step, total, loss: losses.append(loss))
    return losses


#: bfloat16 is emulated, and slow, on a CPU without native support: these run with CI's slow tests
CI_ONLY = (pytest.mark.slow, pytest.mark.ci)


@pytest.mark.parametrize(("method", "arch"), [
    pytest.param("mse", "mlp_sieve", marks=CI_ONLY), pytest.param("diffusion_bc", "mlp_sieve", marks=CI_ONLY),
    pytest.param("mse", "transformer", marks=pytest.mark.slow),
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


#: the flags line of an AMD EPYC (Zen 3) and of an Intel Xeon with AMX, shortened
AVX2_ONLY = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx avx2 fma bmi2\n"
XEON_AMX = "processor\t: 0\nflags\t\t: fpu avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n"


def test_native_cpu_bfloat16_is_read_from_the_cpuinfo_flags():
    from harness.precision import cpu_flags, cpu_native_bfloat16

    assert cpu_flags(AVX2_ONLY) == {"fpu", "sse2", "avx", "avx2", "fma", "bmi2"}
    assert cpu_flags("no flags here\n") == frozenset()
    assert not cpu_native_bfloat16(cpu_flags(AVX2_ONLY))
    assert cpu_native_bfloat16(cpu_flags(XEON_AMX))
    assert cpu_native_bfloat16(frozenset({"avx512_bf16"})) and cpu_native_bfloat16(frozenset({"amx_bf16"}))
    # this machine: its own /proc/cpuinfo
    assert cpu_native_bfloat16() == bool({"amx_bf16", "avx512_bf16"} & cpu_flags())


@pytest.mark.parametrize(("cpuinfo", "auto"), [(AVX2_ONLY, "float32"), (XEON_AMX, "bfloat16")])
def test_auto_picks_bfloat16_only_on_a_cpu_that_computes_it_natively(monkeypatch, cpuinfo, auto):
    from harness import precision

    real = precision.cpu_flags
    monkeypatch.setattr(precision, "cpu_flags", lambda text=None: real(cpuinfo if text is None else text))
    assert precision.resolve_precision("auto", "cpu") == auto
    assert precision.resolve_precision("float32", "cpu") == "float32"
    assert precision.resolve_precision("bfloat16", "cpu") == "bfloat16"  # chosen, not checked here
    slow = precision.slow_precision({"bfloat16"}, "cpu")
    assert (slow is None) == (auto == "bfloat16")
    assert precision.slow_precision({"float32"}, "cpu") is None
    with pytest.raises(ValueError,
                       match="--precision: 'half' is not a precision; valid: auto, float32, bfloat16"):
        precision.resolve_precision("half", "cpu")


@pytest.mark.parametrize("native", [True, False])
def test_auto_on_cuda_asks_torch_whether_the_device_computes_bfloat16(monkeypatch, native):
    from harness import precision

    asked = []
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True:
                        asked.append(including_emulation) or native)
    assert precision.resolve_precision("auto", "cuda") == ("bfloat16" if native else "float32")
    assert asked == [False]  # emulated bfloat16 (an older GPU) is not native
    slow = precision.slow_precision({"bfloat16"}, "cuda")
    assert (slow is None) == native and (native or "does not compute bfloat16 natively" in slow)


def test_the_chosen_precision_is_part_of_the_jobs_config_and_id():
    from harness.protocol import expand, job_from_id
    from harness.registry import SUITES

    suite = SUITES.get("kitchen")
    default = expand(suite, "paper", methods=["mse"])
    fp32 = expand(suite, "paper", methods=["mse"], precision="float32")
    bf16 = expand(suite, "paper", methods=["mse"], precision="bfloat16")
    # every budget trains in float32: --precision float32 is the same jobs
    assert {j.budget_config["precision"] for j in default} == {"float32"}
    assert [j.id for j in fp32] == [j.id for j in default]
    assert {j.budget_config["precision"] for j in bf16} == {"bfloat16"}
    assert all(a.id != b.id and a.resolved()["budget"]["precision"] != b.resolved()["budget"]["precision"]
               for a, b in zip(default, bf16, strict=True))
    # the rest of the config is the same, and a bfloat16 job's id parses back
    assert all({**a.budget_config, "precision": "bfloat16"} == b.budget_config for a, b in zip(default, bf16))
    assert job_from_id(bf16[0].id) == bf16[0] and job_from_id(default[0].id) == default[0]


def test_every_suites_budgets_train_in_float32():
    from harness.registry import SUITES

    for name in SUITES.names():
        for budget in SUITES.get(name).budgets:
            assert budget.precision == "float32", (name, budget.name)

"""Training speed on the CPU: samples per second per architecture at the paper's kitchen batch size,
float32 (every budget's precision) against bfloat16 autocast (``harness run --precision bfloat16``),
mse and diffusion_bc, side by side for the machine it runs on, with whether its CPU computes bfloat16
natively (``harness.precision.cpu_native_bfloat16``: AMX-BF16 or AVX512-BF16) in each case's extra_info
and the printed table's heading.

Kitchen shapes (observation (2, 30), action 9), random data (speed does not depend on it), one torch thread (a
job's share of the cores in a grid). Each case: a short warm-up fit, then ``ROUNDS`` fits of ``STEPS``
optimiser steps (batches, forward, loss, backward, Adam), the fastest one's steps timed over their steady part
(``train/steady_seconds_per_epoch``: the first few steps, and a compile, left out); bfloat16 on a CPU that
only emulates it (about 20x slower) times all of ``EMULATED_STEPS`` after a one-step warm-up. The data are 20
x 1024 rows: every epoch's last batch is whole (a compiled head meets one shape). ``optimizer=loop`` is the
previous Adam (one kernel per parameter), ``fused`` today's. ``attention`` (transformer only): ``pairwise``
the eager head's (one elementwise product over every pair of tokens, summed per head by a matrix product:
methods.nets.EncoderBlock.attend); ``compiled`` the head a long run trains with
(``methods.training.compiles``: a transformer on the CPU for at least ``COMPILE_MIN_STEPS`` steps;
``torch.compile`` of the head, its attention in the form Inductor fuses); ``math`` softmax(q k^T / sqrt(d)) v
in three batched operations; ``sdpa`` PyTorch's fused CPU kernel; ``none`` no attention at all (each token's
own values: the floor of the block's other operators, not the same function). The summary gives each
transformer case's time per training sample against the MLP sieve's, measured in the same run (issue: within
1.5x).

    .venv/bin/python -m pytest benchmarks/test_training_speed.py --benchmark-only -m ''
"""

import numpy as np
import pytest
import torch

from harness.api import Dataset
from harness.device import cpu_model
from harness.precision import cpu_native_bfloat16
from harness.registry import METHODS
from harness.specs import Budget

OBS_SHAPE, ACTION_DIM = (2, 30), 9
PAPER_BATCH = {"basic_mlp": 512, "mlp_sieve": 512, "transformer": 1024}
STEPS = 40
#: timed fits of each case (a new model each): its step time is the fastest round's
ROUNDS = 3
#: rows of random data: whole batches of 512 and of 1024 (every epoch's last batch full)
ROWS = 20 * 1024
#: timed steps of bfloat16 where the CPU emulates it (a transformer step at batch 1024 takes seconds)
EMULATED_STEPS = 4


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(ROWS, *OBS_SHAPE)).astype(np.float32)
    acts = np.tanh(rng.normal(size=(ROWS, ACTION_DIM))).astype(np.float32)
    return Dataset("random", obs, acts, "random")


def _math_attend(self, x: torch.Tensor) -> torch.Tensor:
    """The previous commit's EncoderBlock.attend: three batched operations per block."""
    b, n, _ = x.shape
    q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
    y = ((q @ k.transpose(-1, -2)) * self.head_dim ** -0.5).softmax(-1) @ v
    return self.proj(y.transpose(1, 2).reshape(b, n, self.heads * self.head_dim))


def _sdpa_attend(self, x: torch.Tensor) -> torch.Tensor:
    """EncoderBlock.attend by PyTorch's fused attention kernel."""
    b, n, _ = x.shape
    q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
    y = torch.nn.functional.scaled_dot_product_attention(q, k, v)
    return self.proj(y.transpose(1, 2).reshape(b, n, self.heads * self.head_dim))


def _no_attend(self, x: torch.Tensor) -> torch.Tensor:
    """Not attention: each token's own value projection, so the block costs its projections, MLP and norms
    alone (the floor that no attention kernel gets below)."""
    return self.proj(self.qkv(x).split(self.heads * self.head_dim, dim=-1)[2])


CASES = ([(a, o, "pairwise") for a in PAPER_BATCH for o in ("fused", "loop")]
         + [("transformer", "fused", a) for a in ("compiled", "math", "sdpa", "none")])
ATTENDS = {"math": _math_attend, "sdpa": _sdpa_attend, "none": _no_attend}


@pytest.mark.parametrize(("arch", "optimizer", "attention"), CASES)
@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
@pytest.mark.parametrize("method", ["mse", "diffusion_bc"])
def test_training_samples_per_second(benchmark, monkeypatch, data, method, arch, precision, optimizer,
                                     attention):
    native = cpu_native_bfloat16()
    emulated = precision == "bfloat16" and not native
    if attention in ATTENDS:
        from methods.nets import EncoderBlock

        monkeypatch.setattr(EncoderBlock, "attend", ATTENDS[attention])
    if attention == "compiled":
        if emulated:
            pytest.skip("bfloat16 is emulated on this CPU: harness run refuses it")
        from methods import training

        # a long run's head, at the benchmark's few steps
        monkeypatch.setattr(training, "COMPILE_MIN_STEPS", 0)
    if optimizer == "loop":
        adam = torch.optim.Adam
        monkeypatch.setattr(torch.optim, "Adam", lambda params, **kw: adam(params, **{**kw, "fused": False}))
    cls = METHODS.get(method)
    bs = PAPER_BATCH[arch]

    def fit(steps: int) -> dict:
        model = cls(cls.Config(), OBS_SHAPE, ACTION_DIM, arch, seed=0)
        return model.fit(data, Budget(name="paper", epochs=1000, batch_size=bs, lr=1e-3, max_steps=steps,
                                      precision=precision))

    # warm-up: allocator, kernels, Inductor's on-disk cache (the timed fit's compile, left out of its steady
    # steps, then reads its kernels from there)
    fit(1 if emulated else 5)
    outs = []
    benchmark.pedantic(lambda n: outs.append(fit(n)), args=(EMULATED_STEPS if emulated else STEPS,),
                       rounds=1 if emulated else ROUNDS, iterations=1)

    def per_step_of(out: dict) -> float:
        steady = out.get("train/steady_seconds_per_epoch")
        # a few emulated steps have no steady part: all of them
        return steady / (ROWS // bs) if steady is not None else out["train/seconds"] / out["train/steps"]

    per_step = min(per_step_of(o) for o in outs)  # the round least disturbed by the machine's other work
    out = outs[-1]
    assert all(o["train/compiled"] == (attention == "compiled") for o in outs)
    benchmark.extra_info.update({"ms_per_step": per_step * 1e3, "samples_per_second": bs / per_step,
                                 "us_per_sample": per_step / bs * 1e6, "arch": arch, "method": method,
                                 "attention": attention, "optimizer": optimizer,
                                 "batch": bs, "steps": out["train/steps"], "precision": precision,
                                 "compiled": bool(out["train/compiled"]),
                                 "cpu_model": cpu_model(), "cpu_native_bfloat16": native})
    assert np.isfinite(out["train/final_loss"])


@pytest.mark.parametrize("rows", ["distinct", "every"])
@pytest.mark.parametrize("method", ["mse", "diffusion_bc"])
def test_claw_training_samples_per_second(benchmark, monkeypatch, method, rows):
    """The claw's quick budget (batch 256, lr 3e-3) on its 20,000 demonstrations of 7 images, mlp_sieve with
    the CNN: repeated images encoded once each (``distinct``, methods.nets.distinct_rows) against every row
    encoded (``every``, the previous commit's encoder)."""
    from envs.claw.env import ClawEnv
    from methods import nets

    if rows == "every":
        monkeypatch.setattr(nets, "distinct_rows", lambda obs: None)
    env = ClawEnv()
    demos = env.demonstrations()
    cls = METHODS.get(method)

    def fit(steps: int) -> dict:
        model = cls(cls.Config(), env.obs_shape, env.action_dim, "mlp_sieve", seed=0)
        return model.fit(demos, Budget(name="quick", epochs=40, batch_size=256, lr=3e-3, max_steps=steps))

    fit(3)
    out = benchmark.pedantic(fit, args=(STEPS,), rounds=1, iterations=1)
    per_step = out["train/seconds"] / out["train/steps"]
    benchmark.extra_info.update({"ms_per_step": per_step * 1e3, "samples_per_second": 256 / per_step,
                                 "batch": 256, "quick_training_s": per_step * 40 * 20000 / 256})
    assert np.isfinite(out["train/final_loss"])

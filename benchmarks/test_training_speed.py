"""Training speed on the CPU: samples per second per architecture at the paper's kitchen batch size,
float32 (every budget's precision) against bfloat16 autocast (``harness run --precision bfloat16``),
mse and diffusion_bc, side by side for the machine it runs on, with whether its CPU computes bfloat16
natively (``harness.precision.cpu_native_bfloat16``: AMX-BF16 or AVX512-BF16) in each case's extra_info
and the printed table's heading.

Kitchen shapes (observation (2, 30), action 9), random data (speed does not depend on it), one torch
thread (a job's share of the cores in a grid). Each case: a short warm-up fit, then ``STEPS`` timed
optimiser steps (``train/seconds`` times the loop only: batches, forward, loss, backward, Adam); bfloat16
on a CPU that only emulates it (about 20x slower) times ``EMULATED_STEPS`` after a one-step warm-up.
float32 is the training loop as it was before the precision option (the same code path);
``optimizer=loop`` is the previous commit's Adam (one kernel per parameter), ``fused`` today's;
``attention`` (transformer only): ``pairwise`` today's (one elementwise product over every pair of tokens,
summed per head by a matrix product: methods.nets.EncoderBlock.attend), ``math`` the previous commit's
(softmax(q k^T / sqrt(d)) v in three batched operations), ``sdpa`` PyTorch's fused CPU kernel, ``compiled``
the same function written out per feature and compiled (``torch.compile``), ``none`` no attention at all (each
token's own values: the floor of the block's other operators, not the same function). The summary
gives each transformer case's time per training sample against the MLP sieve's, measured in the same run
(issue: within 1.5x).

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
#: timed steps of bfloat16 where the CPU emulates it (a transformer step at batch 1024 takes seconds)
EMULATED_STEPS = 4


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(20000, *OBS_SHAPE)).astype(np.float32)
    acts = np.tanh(rng.normal(size=(20000, ACTION_DIM))).astype(np.float32)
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


def _unrolled_core(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int,
                   head_dim: int) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) v per head with each head's dot product written out over its features: only
    elementwise operations and small reductions, which ``torch.compile`` fuses into a few loops."""
    b, n, _ = q.shape
    q = q.reshape(b, n, 1, heads, head_dim) * head_dim ** -0.5
    k = k.reshape(b, 1, n, heads, head_dim)
    scores = sum(q[..., i] * k[..., i] for i in range(head_dim))  # (b, query, key, head)
    v = v.reshape(b, 1, n, heads, head_dim)
    return (scores.softmax(2).unsqueeze(-1) * v).sum(2).reshape(b, n, heads * head_dim)


_compiled_core = None


def _compiled_attend(self, x: torch.Tensor) -> torch.Tensor:
    """EncoderBlock.attend with its core compiled (``torch.compile``, Inductor's C++ on the CPU); the first
    call compiles (the warm-up fit)."""
    global _compiled_core
    if _compiled_core is None:
        _compiled_core = torch.compile(_unrolled_core, dynamic=False)
    q, k, v = self.qkv(x).split(self.heads * self.head_dim, dim=-1)
    return self.proj(_compiled_core(q, k, v, self.heads, self.head_dim))


def _no_attend(self, x: torch.Tensor) -> torch.Tensor:
    """Not attention: each token's own value projection, so the block costs its projections, MLP and norms
    alone (the floor that no attention kernel gets below)."""
    return self.proj(self.qkv(x).split(self.heads * self.head_dim, dim=-1)[2])


CASES = ([(a, o, "pairwise") for a in PAPER_BATCH for o in ("fused", "loop")]
         + [("transformer", "fused", a) for a in ("math", "sdpa", "compiled", "none")])
ATTENDS = {"math": _math_attend, "sdpa": _sdpa_attend, "compiled": _compiled_attend, "none": _no_attend}


@pytest.mark.parametrize(("arch", "optimizer", "attention"), CASES)
@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
@pytest.mark.parametrize("method", ["mse", "diffusion_bc"])
def test_training_samples_per_second(benchmark, monkeypatch, data, method, arch, precision, optimizer,
                                     attention):
    if attention in ATTENDS:
        from methods.nets import EncoderBlock

        monkeypatch.setattr(EncoderBlock, "attend", ATTENDS[attention])
    if optimizer == "loop":
        adam = torch.optim.Adam
        monkeypatch.setattr(torch.optim, "Adam", lambda params, **kw: adam(params, **{**kw, "fused": False}))
    cls = METHODS.get(method)
    bs = PAPER_BATCH[arch]

    def fit(steps: int) -> dict:
        model = cls(cls.Config(), OBS_SHAPE, ACTION_DIM, arch, seed=0)
        return model.fit(data, Budget(name="paper", epochs=1000, batch_size=bs, lr=1e-3, max_steps=steps,
                                      precision=precision))

    native = cpu_native_bfloat16()
    emulated = precision == "bfloat16" and not native
    # warm-up: allocator, kernels; a compiled attention also meets the epoch's short last batch (a second
    # shape, compiled once) before the timed steps
    if emulated:
        fit(1)
    else:
        fit(len(data.actions) // bs + 1 if attention == "compiled" else 5)
    out = benchmark.pedantic(fit, args=(EMULATED_STEPS if emulated else STEPS,), rounds=1, iterations=1)
    per_step = out["train/seconds"] / out["train/steps"]
    benchmark.extra_info.update({"ms_per_step": per_step * 1e3, "samples_per_second": bs / per_step,
                                 "us_per_sample": per_step / bs * 1e6, "arch": arch, "method": method,
                                 "attention": attention, "optimizer": optimizer,
                                 "batch": bs, "steps": out["train/steps"], "precision": precision,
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

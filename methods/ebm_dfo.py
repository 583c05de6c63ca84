"""Implicit BC with derivative-free optimisation (Florence et al. 2021, Algorithm 1).

An energy E(o, a) is trained with InfoNCE against counter-examples drawn uniformly
from the action box; inference resamples a population of candidate actions by
softmax(-E), perturbs them with shrinking noise, and reads the final population.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from harness.config import option
from harness.registry import METHODS
from methods.base import Method
from methods.nets import NetConfig, Network

#: (context, candidate) rows per forward pass of DFO inference (whole contexts, at least one). The kitchen's
#: MLP sieve (width 512) scored 16,000 rows at a time at 23-27 us a row and 24,000 or more at 36-47 us (one
#: thread, AMD EPYC, 2026-12-24). Under 2**14 rows a chunk's activations (rows x 512 floats) stay under
#: glibc's largest mmap threshold (32 MiB); larger ones are mapped afresh for every chunk: 512,000 rows
#: (32 contexts x 16,000) took 26.4 s in 131,072-row chunks, 12.8 s of it in the kernel (4.6M page
#: faults), against 11.9 s (0.5 s) in 16,384-row chunks
INFERENCE_ROWS = 2**14


@dataclass(frozen=True)
class EBMDFOConfig(NetConfig):
    """The paper's defaults (its appendix, 'Energy-Based Model Implementation')."""

    counter_examples: int = option(256, "uniform counter-examples per training example (InfoNCE)")
    inference_samples: int = option(16000, "candidate actions in the inference population")
    iterations: int = option(3, "resample-and-perturb iterations at inference")
    noise: float = option(0.33, "initial perturbation scale, in normalised action units")
    noise_decay: float = option(0.5, "perturbation scale multiplier per iteration")
    bound_margin: float = option(0.05, "widen the training actions' box by this share of its size")


@dataclass(frozen=True)
class EBMSampler:
    """How actions are read from the final population."""

    select: str = option("sample", "sample: draw by softmax(-E); argmax: the lowest-energy candidate")

    def __post_init__(self) -> None:
        if self.select not in ("sample", "argmax"):
            raise ValueError(f"select must be sample or argmax, not {self.select!r}")


class EnergyModel(Method):
    """What both implicit-BC variants share: the energy network, the action box, the InfoNCE loss."""

    Sampler = EBMSampler
    relative_cost = 4.0  # the energy of every counter-example is a forward pass

    def build(self) -> nn.Module:
        return Network(self.arch, self.obs_shape, out_dim=1, action_dim=self.action_dim,
                       **self.encoder_options)

    def prepare(self, actions: np.ndarray) -> None:
        lo, hi = actions.min(0), actions.max(0)
        pad = self.config.bound_margin * (hi - lo)
        self.extra_state["low"] = torch.as_tensor(lo - pad, dtype=torch.float32)
        self.extra_state["high"] = torch.as_tensor(hi + pad, dtype=torch.float32)

    def uniform(self, shape: tuple[int, ...], gen: torch.Generator) -> torch.Tensor:
        lo, hi = self.extra_state["low"], self.extra_state["high"]
        return lo + torch.rand((*shape, self.action_dim), generator=gen) * (hi - lo)

    def clip(self, a: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(a, self.extra_state["high"]), self.extra_state["low"])

    def energies(self, ctx: torch.Tensor, actions: torch.Tensor, max_rows: int | None = None) -> torch.Tensor:
        """E for each context row and each of its candidates: ctx (B, ...), actions (B, K, D) -> (B, K).

        With ``max_rows``, the head sees at most that many (context, candidate) rows at once (whole context
        rows, at least one): inference over a large population then needs memory for a chunk, not for all
        B x K rows (100 kitchen observations x 16,000 candidates would be 1.6M rows per layer)."""
        b, k, d = actions.shape
        step = b if max_rows is None else max(1, max_rows // k)
        if step < b:
            return torch.cat([self.energies(c, a) for c, a in zip(ctx.split(step), actions.split(step))])
        return self.net.head(ctx.repeat_interleave(k, dim=0), actions.reshape(b * k, d)).reshape(b, k)

    def info_nce(self, ctx: torch.Tensor, actions: torch.Tensor, negatives: torch.Tensor) -> torch.Tensor:
        cands = torch.cat([actions.unsqueeze(1), negatives], dim=1)  # the true action is candidate 0
        logits = -self.energies(ctx, cands)
        return F.cross_entropy(logits, torch.zeros(len(actions), dtype=torch.long))

    def read_out(self, pop: torch.Tensor, energy: torch.Tensor, n: int, gen: torch.Generator,
                 sampler: Any) -> torch.Tensor:
        """n actions per row from a final population (B, S, D) with energies (B, S)."""
        if sampler.select == "argmax":
            best = energy.argmin(dim=1)
            return pop[torch.arange(len(pop)), best].unsqueeze(1).expand(-1, n, -1).clone()
        idx = torch.multinomial(torch.softmax(-energy, dim=1), n, replacement=True, generator=gen)
        return torch.gather(pop, 1, idx.unsqueeze(-1).expand(-1, -1, self.action_dim))

    @torch.no_grad()
    def energy(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Energies of env-unit actions (B, K, D) for observations (B, ...): for landscape figures."""
        with self.on_device():
            ctx = self.net.encode(self.scale_obs(torch.as_tensor(np.ascontiguousarray(obs)).to(self.device)))
            a = (torch.as_tensor(actions, dtype=torch.float32).to(self.device) - self.act_mean) / self.act_std
            return self.energies(ctx, a).cpu().numpy()


@METHODS.register("ebm_dfo")
class EBMDFO(EnergyModel):
    """Implicit BC: an energy model trained with uniform counter-examples, sampled by derivative-free
    optimisation."""

    Config = EBMDFOConfig

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        negatives = self.uniform((len(actions), self.config.counter_examples), gen)
        return self.info_nce(self.net.encode(obs), actions, negatives)

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        cfg = self.config
        ctx = self.net.encode(obs)
        pop = self.uniform((len(obs), cfg.inference_samples), gen)
        noise = cfg.noise
        for _ in range(cfg.iterations):
            energy = self.energies(ctx, pop, INFERENCE_ROWS)
            idx = torch.multinomial(torch.softmax(-energy, dim=1), cfg.inference_samples, replacement=True,
                                    generator=gen)
            pop = torch.gather(pop, 1, idx.unsqueeze(-1).expand(-1, -1, self.action_dim))
            pop = self.clip(pop + noise * torch.randn(pop.shape, generator=gen))
            noise *= cfg.noise_decay
        return self.read_out(pop, self.energies(ctx, pop, INFERENCE_ROWS), n, gen, sampler)

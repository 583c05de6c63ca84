"""Diffusion with classifier-free guidance (the paper's section 3.3).

Training replaces the observation context by zeros with probability ``obs_dropout``,
so one network predicts both the conditional and the unconditional noise; sampling
uses eps = (1 + w) eps(a, o, tau) - w eps(a, tau). With w = 0 the unconditional
network is never called, so the samples equal the plain sampler's for the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from harness.config import option
from harness.registry import METHODS
from methods.diffusion import DiffusionBC, DiffusionConfig, DiffusionSampler
from methods.nets import Denoiser, drop_context


@dataclass(frozen=True)
class DiffusionCFGConfig(DiffusionConfig):
    """Diffusion BC's schedule plus the observation dropout of classifier-free guidance."""

    obs_dropout: float = option(0.1, "probability of training on a zeroed observation context")


@dataclass(frozen=True)
class DiffusionCFGSampler(DiffusionSampler):
    """The guidance weight."""

    w: float = option(0.0, "guidance weight w: eps = (1 + w) eps_cond - w eps_uncond")


@METHODS.register("diffusion_cfg")
class DiffusionCFG(DiffusionBC):
    """Diffusion trained with observation dropout 0.1, sampled with classifier-free guidance weight w."""

    Config = DiffusionCFGConfig
    Sampler = DiffusionCFGSampler

    def context(self, obs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        return drop_context(self.net.encode(obs), self.config.obs_dropout, gen)

    def contexts(self, den: Denoiser, ctx: torch.Tensor, sampler: Any) -> list[torch.Tensor]:
        return [den.context(ctx)] + ([den.context(torch.zeros_like(ctx))] if sampler.w else [])

    def guided_eps(self, den: Denoiser, contexts: list[torch.Tensor], a: torch.Tensor, tau: int,
                   sampler: Any) -> torch.Tensor:
        cond = den.eps(contexts[0], a, tau)
        if sampler.w == 0:
            return cond
        return (1 + sampler.w) * cond - sampler.w * den.eps(contexts[1], a, tau)

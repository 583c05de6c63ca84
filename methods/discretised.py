"""Discretised: each action dimension in uniform bins, an independent classifier per dimension.

Because the dimensions are sampled independently, the joint can put mass on bin
combinations that never occur together (the paper's 'uncoordinated' actions).

With ``obs_dropout`` > 0 the same network also learns p(bin) without the observation,
and the sampler's guidance weight ``w`` gives classifier-free guidance for a categorical
policy: logits (1 + w) log p(bin | o) - w log p(bin), the didactic grid world's model.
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
from methods.nets import NetConfig, Network, drop_context


@dataclass(frozen=True)
class DiscretisedConfig(NetConfig):
    """Bins per action dimension (the paper: 20)."""

    n_bins: int = option(20, "uniform bins per action dimension, spanning the training actions' range")
    obs_dropout: float = option(0.0, "probability of training on a zeroed observation context (for guidance)")


@dataclass(frozen=True)
class DiscretisedSampler:
    """Classifier-free guidance of the per-dimension categorical policies."""

    w: float = option(0.0,
                      "guidance weight: logits (1 + w) log p(bin|o) - w log p(bin); needs obs_dropout > 0")


@METHODS.register("discretised")
class Discretised(Method):
    """Classify each action dimension's bin independently; sample bins, return their centres."""

    Config = DiscretisedConfig
    Sampler = DiscretisedSampler

    def build(self) -> nn.Module:
        return Network(self.arch, self.obs_shape, out_dim=self.action_dim * self.config.n_bins,
                       **self.encoder_options)

    def prepare(self, actions: np.ndarray) -> None:
        lo, hi = actions.min(0), actions.max(0)
        self.extra_state["low"] = torch.as_tensor(lo, dtype=torch.float32)
        self.extra_state["high"] = torch.as_tensor(hi, dtype=torch.float32)

    def _logits(self, obs: torch.Tensor, gen: torch.Generator | None = None, drop_all: bool = False
                ) -> torch.Tensor:
        ctx = self.net.encode(obs)
        if drop_all:
            ctx = torch.zeros_like(ctx)
        elif gen is not None and self.config.obs_dropout > 0:
            ctx = drop_context(ctx, self.config.obs_dropout, gen)
        return self.net.head(ctx).reshape(len(obs), self.action_dim, self.config.n_bins)

    def _bin(self, actions: torch.Tensor) -> torch.Tensor:
        lo, hi = self.extra_state["low"], self.extra_state["high"]
        frac = (actions - lo) / (hi - lo).clamp_min(1e-8)
        return (frac * self.config.n_bins).long().clamp(0, self.config.n_bins - 1)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        logits = self._logits(obs, gen)
        return F.cross_entropy(logits.reshape(-1, self.config.n_bins), self._bin(actions).reshape(-1))

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        log_p = torch.log_softmax(self._logits(obs), dim=-1)  # (B, D, bins)
        if sampler.w:
            if self.config.obs_dropout <= 0:
                raise ValueError("guidance (w != 0) needs a model trained with obs_dropout > 0")
            log_p = ((1 + sampler.w) * log_p
                     - sampler.w * torch.log_softmax(self._logits(obs, drop_all=True), -1))
        probs = torch.softmax(log_p, dim=-1)
        b, d, k = probs.shape
        idx = torch.multinomial(probs.reshape(b * d, k), n, replacement=True, generator=gen)  # (B*D, n)
        idx = idx.reshape(b, d, n).transpose(1, 2)  # (B, n, D)
        lo, hi = self.extra_state["low"], self.extra_state["high"]
        return lo + (idx.float() + 0.5) / k * (hi - lo)

"""Mean-variance: a diagonal Gaussian p(a|o), trained by negative log-likelihood, sampled."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from harness.config import option
from harness.registry import METHODS
from methods.base import Method
from methods.nets import NetConfig, Network


@dataclass(frozen=True)
class MeanVarConfig(NetConfig):
    """Bounds on the predicted log-variance, for a stable NLL."""

    min_log_var: float = option(-10.0, "lower clamp of the predicted log-variance")
    max_log_var: float = option(4.0, "upper clamp of the predicted log-variance")


@METHODS.register("mean_var")
class MeanVar(Method):
    """Predict a mean and a variance per action dimension; sample from that Gaussian."""

    Config = MeanVarConfig

    def build(self) -> nn.Module:
        return Network(self.arch, self.obs_shape, out_dim=2 * self.action_dim, **self.encoder_options)

    def _split(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_var = out.chunk(2, dim=-1)
        return mean, log_var.clamp(self.config.min_log_var, self.config.max_log_var)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        mean, log_var = self._split(self.net(obs))
        return 0.5 * (log_var + (actions - mean) ** 2 * torch.exp(-log_var)).mean()

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        mean, log_var = self._split(self.net(obs))
        z = torch.randn((len(obs), n, self.action_dim), generator=gen)
        return mean.unsqueeze(1) + torch.exp(0.5 * log_var).unsqueeze(1) * z

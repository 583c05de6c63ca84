"""MSE: a point estimate of the action, trained with mean squared error."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from harness.registry import METHODS
from methods.base import Method
from methods.nets import NetConfig, Network


@dataclass(frozen=True)
class MSEConfig(NetConfig):
    """MSE has no options beyond the architecture and the budget."""


@METHODS.register("mse")
class MSE(Method):
    """Regress the action; every sample is the same point (the conditional mean)."""

    Config = MSEConfig

    def build(self) -> nn.Module:
        return Network(self.arch, self.obs_shape, out_dim=self.action_dim, **self.encoder_options)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        return ((self.net(obs) - actions) ** 2).mean()

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator, sampler: Any) -> torch.Tensor:
        return self.net(obs).unsqueeze(1).expand(-1, n, -1).clone()

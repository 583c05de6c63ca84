"""MSE: a point estimate of the action, trained with mean squared error.

A binary action dimension (an env's ``action_kinds``: a click) is a logit trained by binary cross-entropy
instead, and sampled as 0 or 1 (above or below p = 0.5), as the paper does for CSGO's left click.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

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

    def _binary(self) -> torch.Tensor | None:
        """A boolean mask of the binary dimensions (None: there are none)."""
        if "binary" not in self.action_kinds:
            return None
        return torch.tensor([k == "binary" for k in self.action_kinds], device=self.act_mean.device)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        out = self.net(obs)
        binary = self._binary()
        if binary is None:
            return ((out - actions) ** 2).mean()
        # per dimension: squared error of the continuous ones, cross-entropy of the 0/1 targets of the binary
        target = (actions * self.act_std + self.act_mean).clamp(0, 1)
        bce = F.binary_cross_entropy_with_logits(out, target, reduction="none")
        return torch.where(binary, bce, (out - actions) ** 2).mean()

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        out = self.net(obs)
        binary = self._binary()
        if binary is not None:  # a click where p > 0.5, in normalised units
            out = torch.where(binary, ((out > 0).float() - self.act_mean) / self.act_std, out)
        return out.unsqueeze(1).expand(-1, n, -1).clone()

"""K-Means + residual (BeT's core): classify the cluster, then add an observation-dependent offset."""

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
from methods.kmeans import fit_centres, nearest
from methods.nets import NetConfig, Network


@dataclass(frozen=True)
class KMeansResidualConfig(NetConfig):
    """Clusters and the weight of the residual loss."""

    n_clusters: int = option(64, "K-Means clusters over all training actions")
    residual_weight: float = option(100.0, "weight of the residual MSE beside the cluster cross-entropy "
                                           "(the paper is silent; the official code and BeT: 100)")


@METHODS.register("kmeans_residual")
class KMeansResidual(Method):
    """Sample a cluster, then return its centre plus the predicted residual for that cluster."""

    Config = KMeansResidualConfig

    def build(self) -> nn.Module:
        k = self.config.n_clusters
        return Network(self.arch, self.obs_shape, out_dim=k + k * self.action_dim, **self.encoder_options)

    def prepare(self, actions: np.ndarray) -> None:
        self.extra_state["centres"] = fit_centres(actions, self.config.n_clusters, self.seed)

    def _heads(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k = self.config.n_clusters
        out = self.net(obs)
        used = len(self.extra_state["centres"])
        return out[:, :used], out[:, k:].reshape(len(obs), k, self.action_dim)[:, :used]

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        centres = self.extra_state["centres"]
        logits, residuals = self._heads(obs)
        label = nearest(actions, centres)
        offset = residuals[torch.arange(len(obs)), label]
        target = actions - centres[label]
        return F.cross_entropy(logits, label) + self.config.residual_weight * ((offset - target) ** 2).mean()

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        centres = self.extra_state["centres"]
        logits, residuals = self._heads(obs)
        idx = torch.multinomial(torch.softmax(logits, dim=-1), n, replacement=True, generator=gen)  # (B, n)
        picked = torch.gather(residuals, 1, idx.unsqueeze(-1).expand(-1, -1, self.action_dim))
        return centres[idx] + picked

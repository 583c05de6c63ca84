"""K-Means: cluster all training actions (scikit-learn), classify the cluster, return its centre."""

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


@dataclass(frozen=True)
class KMeansConfig(NetConfig):
    """Number of clusters (the paper: 64 in the kitchen, 10 in the claw)."""

    n_clusters: int = option(64, "K-Means clusters over all training actions")


def fit_centres(actions: np.ndarray, k: int, seed: int) -> torch.Tensor:
    from sklearn.cluster import KMeans

    k = min(k, len(np.unique(actions, axis=0)))
    km = KMeans(n_clusters=k, n_init=4, random_state=seed).fit(actions.astype(np.float64))
    return torch.as_tensor(km.cluster_centers_, dtype=torch.float32)


def nearest(actions: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    return torch.cdist(actions, centres).argmin(dim=-1)


@METHODS.register("kmeans")
class KMeansBC(Method):
    """Classify which K-Means cluster the action falls in; sample a cluster, return its centre."""

    Config = KMeansConfig

    def build(self) -> nn.Module:
        return Network(self.arch, self.obs_shape, out_dim=self.config.n_clusters, **self.encoder_options)

    def prepare(self, actions: np.ndarray) -> None:
        self.extra_state["centres"] = fit_centres(actions, self.config.n_clusters, self.seed)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        centres = self.extra_state["centres"]
        return F.cross_entropy(self.net(obs)[:, : len(centres)], nearest(actions, centres))

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        centres = self.extra_state["centres"]
        probs = torch.softmax(self.net(obs)[:, : len(centres)], dim=-1)
        idx = torch.multinomial(probs, n, replacement=True, generator=gen)
        return centres[idx]

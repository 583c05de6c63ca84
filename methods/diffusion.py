"""Diffusion BC: a DDPM over actions conditioned on the observation (the paper's section 3).

Training minimises the epsilon-prediction loss with tau ~ U{1..T}; sampling is the
paper's Algorithm 1 (ancestral DDPM sampling). The paper leaves sigma_tau open; Ho et al.
(2020) give two choices, sigma^2 = beta and the posterior variance
beta~_tau = beta_tau (1 - alpha_bar_{tau-1}) / (1 - alpha_bar_tau). The default is the
posterior variance: with T=50 it adds far less noise in the last steps, which measurably
puts more claw samples inside the toys; ``variance="beta"`` gives the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from harness.config import option
from harness.registry import METHODS
from methods.base import Method
from methods.nets import Network


@dataclass(frozen=True)
class DiffusionConfig:
    """DDPM hyperparameters (the paper's defaults)."""

    n_timesteps: int = option(50, "denoising steps T (the paper: 50; 20 for the aim game)")
    beta_min: float = option(1e-4, "first value of the linear beta schedule")
    beta_max: float = option(0.02, "last value of the linear beta schedule")
    variance: str = option("posterior", "sampling noise sigma_tau^2: posterior (beta~_tau) or beta (beta_tau)")

    def __post_init__(self) -> None:
        if self.variance not in ("posterior", "beta"):
            raise ValueError(f"variance must be posterior or beta, not {self.variance!r}")


class Schedule:
    """The DDPM variance schedule, indexed by tau = 1..T (index 0 is unused)."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        T = cfg.n_timesteps
        beta = torch.linspace(cfg.beta_min, cfg.beta_max, T, dtype=torch.float64)
        self.T = T
        self.beta = torch.cat([torch.zeros(1, dtype=torch.float64), beta]).float()
        alpha = 1 - self.beta
        self.alpha = alpha
        self.alpha_bar = torch.cumprod(alpha.double(), 0).float()
        if cfg.variance == "beta":
            self.sigma = self.beta.sqrt()
        else:
            var = self.beta.clone()
            var[2:] = (1 - self.alpha_bar[1:-1]) / (1 - self.alpha_bar[2:]) * self.beta[2:]
            self.sigma = var.sqrt()


@METHODS.register("diffusion_bc")
class DiffusionBC(Method):
    """Denoise Gaussian noise into an action in T steps, conditioned on the observation."""

    Config = DiffusionConfig

    def build(self) -> nn.Module:
        self.schedule = Schedule(self.config)
        return Network(self.arch, self.obs_shape, out_dim=self.action_dim, action_dim=self.action_dim,
                       n_timesteps=self.config.n_timesteps)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        s = self.schedule
        tau = torch.randint(1, s.T + 1, (len(actions),), generator=gen)
        z = torch.randn(actions.shape, generator=gen)
        ab = s.alpha_bar[tau].unsqueeze(-1)
        noisy = ab.sqrt() * actions + (1 - ab).sqrt() * z
        return ((self.net(obs, noisy, tau) - z) ** 2).mean()

    def denoise_step(self, ctx: torch.Tensor, a: torch.Tensor, tau: int, gen: torch.Generator) -> torch.Tensor:
        """One step of Algorithm 1: a_tau -> a_{tau-1}."""
        s = self.schedule
        t = torch.full((len(a),), tau, dtype=torch.long)
        eps = self.net.head(ctx, a, t)
        mean = (a - (1 - s.alpha[tau]) / (1 - s.alpha_bar[tau]).sqrt() * eps) / s.alpha[tau].sqrt()
        if tau > 1:
            mean = mean + s.sigma[tau] * torch.randn(a.shape, generator=gen)
        return mean

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator, sampler: Any) -> torch.Tensor:
        b = len(obs)
        ctx = self.net.encode(obs).repeat_interleave(n, dim=0)  # the observation is encoded once
        a = torch.randn((b * n, self.action_dim), generator=gen)
        for tau in range(self.schedule.T, 0, -1):
            a = self.denoise_step(ctx, a, tau, gen)
        return a.reshape(b, n, self.action_dim)

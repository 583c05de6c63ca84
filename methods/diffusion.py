"""Diffusion BC: a DDPM over actions conditioned on the observation (the paper's section 3).

Training minimises the epsilon-prediction loss with tau ~ U{1..T}; sampling is the
paper's Algorithm 1 (ancestral DDPM sampling). The paper leaves sigma_tau open; Ho et al.
(2020) give two choices, sigma^2 = beta (the official code's, the default) and the posterior
variance beta~_tau = beta_tau (1 - alpha_bar_{tau-1}) / (1 - alpha_bar_tau), which adds far
less noise in the last steps. It is a sampler option (``variance``): one trained model is
sampled both ways.
"""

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
class DiffusionConfig(NetConfig):
    """DDPM hyperparameters (the paper's defaults)."""

    n_timesteps: int = option(50, "denoising steps T (the paper: 50; 20 for the aim game)")
    beta_min: float = option(1e-4, "first value of the linear beta schedule")
    beta_max: float = option(0.02, "last value of the linear beta schedule")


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
        var = self.beta.clone()
        var[2:] = (1 - self.alpha_bar[1:-1]) / (1 - self.alpha_bar[2:]) * self.beta[2:]
        #: sigma_tau per ``DiffusionSampler.variance``
        self.sigmas = {"beta": self.beta.sqrt(), "posterior": var.sqrt()}


@dataclass(frozen=True)
class DiffusionSampler:
    """Sampling schemes of one trained diffusion model (the paper's Algorithms 1-3)."""

    M: int = option(0, "extra denoising steps at tau=1 after the usual T (Diffusion-X, Algorithm 2)")
    kde_samples: int = option(0, "draw this many samples, return the one most likely under a Gaussian KDE "
                                 "of them (Diffusion-KDE, Algorithm 3; 0: off)")
    kde_bandwidth: float = option(0.4, "KDE bandwidth in the normalised action space")
    variance: str = option("beta", "sampling noise sigma_tau^2: beta (beta_tau: the official code) or posterior "
                                   "(beta~_tau, less noise in the last steps)")

    def __post_init__(self) -> None:
        if self.variance not in ("beta", "posterior"):
            raise ValueError(f"variance must be beta or posterior, not {self.variance!r}")


@METHODS.register("diffusion_bc")
class DiffusionBC(Method):
    """Denoise Gaussian noise into an action in T steps, conditioned on the observation."""

    Config = DiffusionConfig
    Sampler = DiffusionSampler

    def build(self) -> nn.Module:
        self.schedule = Schedule(self.config)
        return Network(self.arch, self.obs_shape, out_dim=self.action_dim, action_dim=self.action_dim,
                       timestep=True, n_timesteps=self.config.n_timesteps, **self.encoder_options)

    def context(self, obs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """The observation context used in training (CFG drops some of it)."""
        return self.net.encode(obs)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        s = self.schedule
        tau = torch.randint(1, s.T + 1, (len(actions),), generator=gen)
        z = torch.randn(actions.shape, generator=gen)
        ab = s.alpha_bar[tau].unsqueeze(-1)
        noisy = ab.sqrt() * actions + (1 - ab).sqrt() * z
        return ((self.net.head(self.context(obs, gen), noisy, tau) - z) ** 2).mean()

    def eps(self, ctx: torch.Tensor, a: torch.Tensor, t: torch.Tensor, sampler: Any) -> torch.Tensor:
        """The predicted noise (CFG mixes in the unconditional prediction)."""
        return self.net.head(ctx, a, t)

    def denoise_step(self, ctx: torch.Tensor, a: torch.Tensor, tau: int, gen: torch.Generator,
                     sampler: Any) -> torch.Tensor:
        """One step of Algorithm 1: a_tau -> a_{tau-1} (no noise is added at tau = 1)."""
        s = self.schedule
        t = torch.full((len(a),), tau, dtype=torch.long)
        eps = self.eps(ctx, a, t, sampler)
        mean = (a - (1 - s.alpha[tau]) / (1 - s.alpha_bar[tau]).sqrt() * eps) / s.alpha[tau].sqrt()
        if tau > 1:
            mean = mean + s.sigmas[sampler.variance][tau] * torch.randn(a.shape, generator=gen)
        return mean

    def denoise(self, ctx: torch.Tensor, gen: torch.Generator, sampler: Any) -> torch.Tensor:
        """Algorithms 1 and 2: T steps, then M more at tau = 1; one action per context row."""
        a = torch.randn((len(ctx), self.action_dim), generator=gen)
        for i in range(self.schedule.T, -sampler.M, -1):
            a = self.denoise_step(ctx, a, max(i, 1), gen, sampler)
        return a

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator, sampler: Any) -> torch.Tensor:
        b = len(obs)
        ctx = self.net.encode(obs)  # the observation is encoded once; only the head runs T times
        k = max(sampler.kde_samples, 1)
        a = self.denoise(ctx.repeat_interleave(n * k, dim=0), gen, sampler)
        if sampler.kde_samples:
            return kde_select(a.reshape(b * n, k, self.action_dim), sampler.kde_bandwidth).reshape(b, n, -1)
        return a.reshape(b, n, self.action_dim)


def kde_select(candidates: torch.Tensor, bandwidth: float) -> torch.Tensor:
    """For each set of candidates (S, K, D): the one of highest Gaussian-KDE density (scikit-learn)."""
    from sklearn.neighbors import KernelDensity

    out = torch.empty(candidates.shape[0], candidates.shape[2], device="cpu")
    for i, cand in enumerate(candidates.cpu().numpy().astype("float64")):
        log_density = KernelDensity(kernel="gaussian", bandwidth=bandwidth).fit(cand).score_samples(cand)
        out[i] = torch.from_numpy(cand[log_density.argmax()])
    return out.to(candidates.device)

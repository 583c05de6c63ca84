"""Architectures shared by every method: observation encoders and trunks.

Every method uses the same network for a given architecture; only the output size
(and whether a noisy action and denoising timestep are inputs) differs. The
observation is encoded once (``encode``) and the head (``head``) can then run many
times on that context, which is what keeps diffusion sampling cheap.
"""

from __future__ import annotations

import math

import torch
from torch import nn

ARCHS = ("basic_mlp", "mlp_sieve")
HIDDEN = 512
EMBED = 128


def sinusoidal(t: torch.Tensor, dim: int, max_period: float = 1000.0) -> torch.Tensor:
    """Sinusoidal embedding of (possibly fractional) timesteps, shape (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float().reshape(-1, 1) * freqs.reshape(1, -1)
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


class SmallCNN(nn.Module):
    """Small pixel encoder: two strided convolutions and a linear layer (uint8 images in)."""

    def __init__(self, obs_shape: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        c, h, w = obs_shape
        # Patchify first (4x4, stride 4), then one strided 3x3 convolution: cheap enough that the
        # encoder costs less than the denoiser on a CPU.
        self.conv = nn.Sequential(
            nn.Conv2d(c, 32, 4, stride=4), nn.GELU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.GELU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n = self.conv(torch.zeros(1, c, h, w)).shape[-1]
        self.fc = nn.Linear(n, out_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.float() / 255.0 - 0.5 if obs.dtype == torch.uint8 else obs.float()
        return self.fc(self.conv(x))


class VectorEmbed(nn.Module):
    """Vector observation embedding: one hidden layer of 128 with leaky ReLU (the paper's appendix)."""

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, EMBED), nn.LeakyReLU(), nn.Linear(EMBED, out_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.float().flatten(1))


def is_image(obs_shape: tuple[int, ...]) -> bool:
    return len(obs_shape) == 3


class Network(nn.Module):
    """An architecture (``basic_mlp`` or ``mlp_sieve``) with a method-specific output size.

    ``action_dim`` > 0 makes the noisy action and the denoising timestep inputs (diffusion);
    0 makes it a plain observation -> output network (mse and the other point/class heads).
    """

    def __init__(self, arch: str, obs_shape: tuple[int, ...], out_dim: int, action_dim: int = 0,
                 n_timesteps: int = 1) -> None:
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"unknown architecture {arch!r}; valid architectures: {', '.join(ARCHS)}")
        self.arch = arch
        self.action_dim = action_dim
        self.n_timesteps = max(n_timesteps, 1)
        image = is_image(obs_shape)
        obs_dim = math.prod(obs_shape)
        denoise = action_dim > 0
        if arch == "basic_mlp":
            # Concatenate the inputs as they are: pixels need an encoder, vectors go in raw.
            self.obs_encoder = SmallCNN(obs_shape, EMBED) if image else nn.Flatten()
            ctx_dim = EMBED if image else obs_dim
            in_dim = ctx_dim + (action_dim + 1 if denoise else 0)
            self.mlp = nn.Sequential(
                nn.Linear(in_dim, HIDDEN), nn.GELU(), nn.Linear(HIDDEN, HIDDEN), nn.GELU(),
                nn.Linear(HIDDEN, HIDDEN), nn.GELU(), nn.Linear(HIDDEN, out_dim),
            )
        else:
            self.obs_encoder = SmallCNN(obs_shape, EMBED) if image else VectorEmbed(obs_dim, EMBED)
            raw = action_dim + 1 if denoise else 0  # raw tau and action re-concatenated after each layer
            if denoise:
                self.t_embed = nn.Sequential(nn.Linear(EMBED, EMBED), nn.LeakyReLU(), nn.Linear(EMBED, EMBED))
                self.a_embed = nn.Sequential(nn.Linear(action_dim, EMBED), nn.LeakyReLU(),
                                             nn.Linear(EMBED, EMBED))
            in_dim = EMBED * (3 if denoise else 1)
            self.l1 = nn.Linear(in_dim, HIDDEN)
            self.l2 = nn.Linear(HIDDEN + raw, HIDDEN)
            self.l3 = nn.Linear(HIDDEN + raw, HIDDEN)
            self.out = nn.Linear(HIDDEN + raw, out_dim)
            self.act = nn.GELU()

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """The observation context, computed once per observation."""
        return self.obs_encoder(obs)

    def head(self, ctx: torch.Tensor, action: torch.Tensor | None = None,
             t: torch.Tensor | None = None) -> torch.Tensor:
        """Output from the context (and, for denoisers, the noisy action and integer timestep)."""
        if self.action_dim:
            assert action is not None and t is not None
            t_raw = (t.float() / self.n_timesteps).reshape(-1, 1)
        if self.arch == "basic_mlp":
            x = torch.cat([ctx, action, t_raw], dim=-1) if self.action_dim else ctx
            return self.mlp(x)
        if self.action_dim:
            x = torch.cat([ctx, self.t_embed(sinusoidal(t, EMBED)), self.a_embed(action)], dim=-1)
            raw = torch.cat([t_raw, action], dim=-1)
            join = lambda h: torch.cat([h, raw], dim=-1)
        else:
            x = ctx
            join = lambda h: h
        h = self.act(self.l1(x))
        h = h + self.act(self.l2(join(h)))
        h = h + self.act(self.l3(join(h)))
        return self.out(join(h))

    def forward(self, obs: torch.Tensor, action: torch.Tensor | None = None,
                t: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.encode(obs), action, t)

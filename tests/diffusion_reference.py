"""Diffusion sampling as the paper's Algorithms 1 and 2 read, written plainly: the whole network head at
every step, tensor schedule constants, one noise draw per step. This is the sampler before the fast
inference path (methods.nets.Denoiser); tests check the fast path against it and the sampling benchmark
times it beside the fast path."""

import numpy as np
import torch


def reference_sample(method, obs: np.ndarray, n: int = 1, seed: int = 0, sampler: dict | None = None) -> np.ndarray:
    """``n`` actions per observation from a diffusion method (diffusion_bc, _x, _cfg), as ``Method.sample``."""
    s, opts = method.schedule, method.sampler_options(sampler)
    w = getattr(opts, "w", 0.0)
    with torch.no_grad():
        gen = torch.Generator().manual_seed(seed)
        ctx = method.net.encode(method.scale_obs(torch.as_tensor(np.ascontiguousarray(obs))))
        ctx = ctx.repeat_interleave(n, dim=0)
        a = torch.randn((len(ctx), method.action_dim), generator=gen)
        for i in range(s.T, -opts.M, -1):
            tau = max(i, 1)
            t = torch.full((len(a),), tau, dtype=torch.long)
            eps = method.net.head(ctx, a, t)
            if w:
                eps = (1 + w) * eps - w * method.net.head(torch.zeros_like(ctx), a, t)
            a = (a - (1 - s.alpha[tau]) / (1 - s.alpha_bar[tau]).sqrt() * eps) / s.alpha[tau].sqrt()
            if tau > 1:
                a = a + s.sigmas[opts.variance][tau] * torch.randn(a.shape, generator=gen)
        return (a * method.act_std + method.act_mean).reshape(len(obs), n, -1).numpy()

"""Diffusion sampling as the paper's Algorithms 1 and 2 read, written plainly: the whole network head at
every step, tensor schedule constants, one noise draw per step. This is the sampler before the fast
inference path (methods.nets.Denoiser); tests check the fast path against it and the sampling benchmark
times it beside the fast path. A sampler with fewer ``steps`` than T runs the respaced chain (Nichol &
Dhariwal 2021): the betas that give the model's alpha_bar at the kept taus."""

import numpy as np
import torch


def reference_sample(method, obs: np.ndarray, n: int = 1, seed: int = 0,
                     sampler: dict | None = None) -> np.ndarray:
    """``n`` actions per observation from a diffusion method (diffusion_bc, _x, _cfg), as
    ``Method.sample``."""
    s, opts = method.schedule, method.sampler_options(sampler)
    w = getattr(opts, "w", 0.0)
    with torch.no_grad():
        gen = torch.Generator().manual_seed(seed)
        ctx = method.net.encode(method.scale_obs(torch.as_tensor(np.ascontiguousarray(obs))))
        ctx = ctx.repeat_interleave(n, dim=0)
        a = torch.randn((len(ctx), method.action_dim), generator=gen)
        steps = opts.steps or s.T
        if steps == s.T:
            taus, alpha, alpha_bar, sigmas = (torch.arange(s.T + 1), s.alpha, s.alpha_bar,
                                              s.sigmas[opts.variance])
        else:
            taus = torch.cat([torch.zeros(1, dtype=torch.long), torch.linspace(1, s.T, steps).round().long()])
            alpha_bar = s.alpha_bar[taus].double()
            alpha_bar[0] = 1.0
            alpha = torch.cat([torch.ones(1, dtype=torch.float64), alpha_bar[1:] / alpha_bar[:-1]])
            beta = 1 - alpha
            posterior = beta.clone()
            posterior[2:] = beta[2:] * (1 - alpha_bar[1:-1]) / (1 - alpha_bar[2:])
            sigmas = (beta if opts.variance == "beta" else posterior).sqrt()
        for i in range(steps, -opts.M, -1):
            i = max(i, 1)
            t = torch.full((len(a),), int(taus[i]), dtype=torch.long)
            eps = method.net.head(ctx, a, t)
            if w:
                eps = (1 + w) * eps - w * method.net.head(torch.zeros_like(ctx), a, t)
            a = ((a - (1 - alpha[i]) / (1 - alpha_bar[i]).sqrt() * eps) / alpha[i].sqrt()).float()
            if i > 1:
                a = a + float(sigmas[i]) * torch.randn(a.shape, generator=gen)
        return (a * method.act_std + method.act_mean).reshape(len(obs), n, -1).numpy()

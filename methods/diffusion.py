"""Diffusion BC: a DDPM over actions conditioned on the observation (the paper's section 3).

Training minimises the epsilon-prediction loss with tau ~ U{1..T}; sampling is the
paper's Algorithm 1 (ancestral DDPM sampling). The paper leaves sigma_tau open; Ho et al.
(2020) give two choices, sigma^2 = beta (the official code's, the default) and the posterior
variance beta~_tau = beta_tau (1 - alpha_bar_{tau-1}) / (1 - alpha_bar_tau), which adds far
less noise in the last steps. It is a sampler option (``variance``): one trained model is
sampled both ways, and so is the deterministic DDIM sampler (Song et al. 2021; ``scheme="ddim"``), with fewer
steps on a respaced schedule.

Beyond the paper, for the diffusion study (docs/suites/kitchen.md, "Why diffusion lags on the kitchen"): the
schedule's shape (``schedule``: the paper's linear betas, or the squared cosine of Nichol & Dhariwal 2021,
whose alpha_bar_T is near 0) and what the network predicts (``prediction``: the noise, as the paper, or the
action itself).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from harness.config import option
from harness.registry import METHODS
from methods import onnx_sampler
from methods.base import Method
from methods.nets import Denoiser, NetConfig, Network, SieveDenoiser
from methods.onnx_sampler import SieveGraph, Step


@dataclass(frozen=True)
class DiffusionConfig(NetConfig):
    """DDPM hyperparameters (the paper's defaults)."""

    n_timesteps: int = option(50, "denoising steps T (the paper: 50; 20 for the aim game)")
    schedule: str = option("linear", "beta schedule: linear (from beta_min to beta_max: the paper) or cosine "
                                     "(alpha_bar = cos^2 of (tau/T + 0.008) / 1.008 * pi/2: Nichol & "
                                     "Dhariwal 2021)")
    beta_min: float = option(1e-4, "first value of the linear beta schedule")
    beta_max: float = option(0.02, "last value of the linear beta schedule (its alpha_bar_T: 0.60 at T = 50)")
    prediction: str = option("epsilon", "what the network predicts: epsilon (the noise: the paper) or action "
                                        "(the clean action itself)")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, valid in (("schedule", SCHEDULES), ("prediction", PREDICTIONS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {', '.join(valid)}, not {getattr(self, name)!r}")
        if self.n_timesteps < 1:
            raise ValueError(f"n_timesteps must be at least 1, not {self.n_timesteps}")
        if self.schedule == "linear" and not 0 < self.beta_min <= self.beta_max < 1:
            raise ValueError(f"the linear schedule needs 0 < beta_min <= beta_max < 1, not {self.beta_min}, "
                             f"{self.beta_max}")


SCHEDULES = ("linear", "cosine")
PREDICTIONS = ("epsilon", "action")
SCHEMES = ("ddpm", "ddim")
#: the cosine schedule's offset s and its largest beta (Nichol & Dhariwal 2021)
COSINE_S, COSINE_MAX_BETA = 0.008, 0.999


def betas(cfg: DiffusionConfig) -> torch.Tensor:
    """beta_1..beta_T of a config's schedule (float64)."""
    T = cfg.n_timesteps
    if cfg.schedule == "linear":
        return torch.linspace(cfg.beta_min, cfg.beta_max, T, dtype=torch.float64)
    t = torch.arange(T + 1, dtype=torch.float64) / T
    f = torch.cos((t + COSINE_S) / (1 + COSINE_S) * torch.pi / 2) ** 2
    return (1 - f[1:] / f[:-1]).clamp(max=COSINE_MAX_BETA)


class Schedule:
    """The DDPM variance schedule, indexed by tau = 1..T (index 0 is unused)."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        T = cfg.n_timesteps
        beta = betas(cfg)
        self.T = T
        self.beta = torch.cat([torch.zeros(1, dtype=torch.float64), beta]).float()
        alpha = 1 - self.beta
        self.alpha = alpha
        self.alpha_bar = torch.cumprod(alpha.double(), 0).float()
        var = self.beta.clone()
        var[2:] = (1 - self.alpha_bar[1:-1]) / (1 - self.alpha_bar[2:]) * self.beta[2:]
        #: sigma_tau per ``DiffusionSampler.variance``
        self.sigmas = {"beta": self.beta.sqrt(), "posterior": var.sqrt()}
        # the sampler's constants as plain numbers:
        # a_{tau-1} = (a_tau - eps_coef eps) inv_sqrt_alpha + sigma z
        self.eps_coef = ([0.0]
                         + [float((1 - alpha[t]) / (1 - self.alpha_bar[t]).sqrt()) for t in range(1, T + 1)])
        self.inv_sqrt_alpha = [float(1 / alpha[t].sqrt()) for t in range(T + 1)]
        self.sigma = {k: [float(x) for x in v] for k, v in self.sigmas.items()}
        #: sqrt(alpha_bar_tau) and sqrt(1 - alpha_bar_tau): an action prediction turned into the noise's
        self.sqrt_ab = [float(x) for x in self.alpha_bar.double().sqrt()]
        self.sqrt_1mab = [float(x) for x in (1 - self.alpha_bar.double()).sqrt()]
        self._plans: dict[tuple[int, int, str, str], tuple[Step, ...]] = {}

    def plan(self, steps: int, M: int, variance: str, scheme: str = "ddpm") -> tuple[Step, ...]:
        """The denoising steps a sampler runs, in order, as (model tau, eps_coef, inv_sqrt_alpha, sigma):
        ``steps`` of the T (all of them when 0 or T; fewer respace the schedule over taus evenly spread on
        1..T, Nichol & Dhariwal 2021: beta'_i = 1 - alpha_bar(s_i) / alpha_bar(s_{i-1}), the model still
        called with its own tau s_i), then M more at the first (Diffusion-X). No noise at the last step.

        ``scheme="ddim"``: the deterministic DDIM update (Song et al. 2021, eta = 0) between the same taus,
        a_prev = sqrt(ab_prev / ab) (a - sqrt(1 - ab) eps) + sqrt(1 - ab_prev) eps, in the same form:
        eps_coef = sqrt(1 - ab) - sqrt(1 - ab_prev) sqrt(ab / ab_prev), inv_sqrt_alpha = sqrt(ab_prev / ab),
        no noise."""
        key = (steps, M, variance, scheme)
        if key not in self._plans:
            n = steps or self.T
            if not 1 <= n <= self.T:
                raise ValueError(f"sampler steps must be 0 (all) or 1..{self.T} (the model's T), not {steps}")
            if scheme == "ddim":
                taus = [0, *sorted({round(t) for t in torch.linspace(1, self.T, n).tolist()})]
                ab = [1.0] + [float(self.alpha_bar[t]) for t in taus[1:]]
                steps_ = [(taus[i], (1 - ab[i]) ** 0.5 - (1 - ab[i - 1]) ** 0.5 * (ab[i] / ab[i - 1]) ** 0.5,
                           (ab[i - 1] / ab[i]) ** 0.5, 0.0) for i in range(1, len(taus))]
                order = [max(i, 1) for i in range(len(taus) - 1, -M, -1)]
                self._plans[key] = tuple(steps_[i - 1] for i in order)
                return self._plans[key]
            if n == self.T:
                taus = list(range(self.T + 1))
                eps_coef, isa, sigma = self.eps_coef, self.inv_sqrt_alpha, self.sigma[variance]
            else:
                taus = [0, *sorted({round(t) for t in torch.linspace(1, self.T, n).tolist()})]
                ab = [1.0] + [float(self.alpha_bar[t]) for t in taus[1:]]
                beta = [0.0] + [1 - ab[i] / ab[i - 1] for i in range(1, len(taus))]
                eps_coef = [0.0] + [beta[i] / (1 - ab[i]) ** 0.5 for i in range(1, len(taus))]
                isa = [1.0] + [1 / (1 - beta[i]) ** 0.5 for i in range(1, len(taus))]
                var = beta if variance == "beta" else [
                    beta[i] * (1 - ab[i - 1]) / (1 - ab[i]) if i > 1 else beta[i] for i in range(len(taus))]
                sigma = [v ** 0.5 for v in var]
            order = [max(i, 1) for i in range(len(taus) - 1, -M, -1)]
            self._plans[key] = tuple((taus[i], eps_coef[i], isa[i], sigma[i] if i > 1 else 0.0)
                                     for i in order)
        return self._plans[key]


@dataclass(frozen=True)
class DiffusionSampler:
    """Sampling schemes of one trained diffusion model (the paper's Algorithms 1-3)."""

    M: int = option(0, "extra denoising steps at tau=1 after the usual T (Diffusion-X, Algorithm 2)")
    kde_samples: int = option(0, "draw this many samples, return the one most likely under a Gaussian KDE "
                                 "of them (Diffusion-KDE, Algorithm 3; 0: off)")
    kde_bandwidth: float = option(0.4, "KDE bandwidth in the normalised action space")
    variance: str = option("beta", "sampling noise sigma_tau^2: beta (beta_tau: the official code) or "
                                   "posterior (beta~_tau, less noise in the last steps)")
    steps: int = option(0, "denoising steps when sampling: 0 = the model's T; fewer respace the schedule "
                           "(Nichol & Dhariwal 2021) and reuse the same trained model")
    scheme: str = option("ddpm", "ddpm (ancestral sampling: the paper's Algorithm 1) or ddim (deterministic, "
                                 "Song et al. 2021; with steps: 5, 10, 20)")

    def __post_init__(self) -> None:
        if self.variance not in ("beta", "posterior"):
            raise ValueError(f"variance must be beta or posterior, not {self.variance!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, not {self.scheme!r}")
        if self.steps < 0 or self.M < 0 or self.kde_samples < 0:
            raise ValueError(f"steps, M and kde_samples must be >= 0, not {self.steps}, {self.M}, "
                             f"{self.kde_samples}")


@METHODS.register("diffusion_bc")
class DiffusionBC(Method):
    """Denoise Gaussian noise into an action in T steps, conditioned on the observation."""

    Config = DiffusionConfig
    Sampler = DiffusionSampler

    def make_schedule(self) -> Any:
        """The noise schedule the network is trained and sampled on (a subclass may bring its own)."""
        return Schedule(self.config)

    def build(self) -> nn.Module:
        self.schedule = self.make_schedule()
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
        target = actions if self.config.prediction == "action" else z
        return ((self.net.head(self.context(obs, gen), noisy, tau) - target) ** 2).mean()

    def denoiser(self) -> Denoiser:
        """The network's head in its sampling form (methods.nets.Denoiser), rebuilt when the weights change
        (learning-curve evaluations sample a model that is still training)."""
        version = tuple(p._version for p in self.net.parameters()) + tuple(
            b._version for b in self.net.buffers())
        cached = self.__dict__.get("_denoiser")
        if cached is None or cached[0] != version or cached[1].net is not self.net:
            with torch.inference_mode(False), torch.no_grad():
                cached = (version, self.net.denoiser())
            self.__dict__["_denoiser"] = cached
        return cached[1]

    def contexts(self, den: Denoiser, ctx: torch.Tensor, sampler: Any) -> list[torch.Tensor]:
        """The per-observation contexts the sampler's noise prediction uses (CFG adds an unconditional
        one)."""
        return [den.context(ctx)]

    def guided_eps(self, den: Denoiser, contexts: list[torch.Tensor], a: torch.Tensor, tau: int,
                   sampler: Any) -> torch.Tensor:
        """The predicted noise (CFG mixes in the unconditional prediction)."""
        return den.eps(contexts[0], a, tau)

    def denoise(self, contexts: list[torch.Tensor], gen: torch.Generator, sampler: Any,
                den: Denoiser | None = None) -> torch.Tensor:
        """Algorithms 1 and 2: the plan's steps a_tau -> a_{tau-1} (no noise added at the last), then M more
        at tau = 1; one action per context row. The schedule's constants are plain numbers, the noise is drawn
        into one buffer, and only the head's own operations run per step; on the CPU the MLP sieve's whole
        chain runs as one ONNX Runtime graph (methods.onnx_sampler), with the same draws."""
        den = den or self.denoiser()
        plan = self.plan(sampler)
        c = contexts[0]
        a = torch.randn((len(c), self.action_dim), generator=gen, device=c.device)
        graph = self._graph(den, plan, c)
        if graph is not None:
            noise = torch.empty((max(graph.n_noisy, 1), len(c), self.action_dim))
            for j in range(graph.n_noisy):
                torch.randn(a.shape, generator=gen, out=noise[j])
            return graph.run(c, a, noise)
        noise = torch.empty_like(a)
        predicts_action = getattr(self.config, "prediction", "epsilon") == "action"
        for tau, eps_coef, inv_sqrt_alpha, sigma in plan:
            eps = self.guided_eps(den, contexts, a, tau, sampler)
            if predicts_action:
                # the noise the predicted action implies: (a_tau - sqrt(ab) a_0) / sqrt(1 - ab)
                eps = (a - self.schedule.sqrt_ab[tau] * eps) / self.schedule.sqrt_1mab[tau]
            a = torch.add(a, eps, alpha=-eps_coef).mul_(inv_sqrt_alpha)
            if sigma > 0:
                a.add_(torch.randn(a.shape, generator=gen, out=noise), alpha=sigma)
        return a

    def plan(self, sampler: Any) -> tuple[Step, ...]:
        """The denoising steps ``sampler`` runs (``Schedule.plan``)."""
        return self.schedule.plan(sampler.steps, sampler.M, sampler.variance, sampler.scheme)

    def _graph(self, den: Denoiser, plan: tuple[Step, ...], c: torch.Tensor) -> SieveGraph | None:
        """The plan as one ONNX Runtime graph, where it applies: the MLP sieve's head on the CPU, the plain
        noise prediction (not CFG's mix, not an action prediction), at most ``onnx_sampler.MAX_ROWS`` rows,
        onnxruntime installed and not turned off; built once per plan."""
        if (not isinstance(den, SieveDenoiser) or c.device.type != "cpu" or len(c) > onnx_sampler.MAX_ROWS
                or type(self).guided_eps is not DiffusionBC.guided_eps or not onnx_sampler.enabled()
                or getattr(self.config, "prediction", "epsilon") == "action"):
            return None
        graphs = den.__dict__.setdefault("_graphs", {})
        if plan not in graphs:
            graphs[plan] = SieveGraph(den, plan, slope=self.net.a_embed[1].negative_slope)
        return graphs[plan]

    @torch.inference_mode()
    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        b = len(obs)
        den = self.denoiser()
        # the observation is encoded (and its share of the head computed) once; only the rest runs T times
        kde = getattr(sampler, "kde_samples", 0)
        k = max(kde, 1)
        contexts = [c.repeat_interleave(n * k, dim=0)
                    for c in self.contexts(den, self.net.encode(obs), sampler)]
        a = self.denoise(contexts, gen, sampler, den)
        if kde:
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

"""Implicit BC with Langevin MCMC (Florence et al. 2021, appendix B.3, with the B.3.1 gradient penalty).

Counter-examples start uniform and follow Langevin dynamics on the current energy
(a <- a - lambda (0.5 dE/da + noise)), with lambda decaying polynomially from
``step_start`` to ``step_end``; sampling runs the same chain for longer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

from harness.config import option
from harness.registry import METHODS
from methods.ebm_dfo import EnergyModel
from methods.nets import NetConfig


@dataclass(frozen=True)
class EBMLangevinConfig(NetConfig):
    """The paper's defaults (its appendix, 'Energy-Based Model Implementation')."""

    counter_examples: int = option(32, "Langevin counter-examples per training example")
    mcmc_steps: int = option(100, "Langevin steps for the counter-examples during training")
    extra_sampling_steps: int = option(100, "further Langevin steps at sampling time")
    noise_scale: float = option(0.5, "scale of the Langevin noise")
    step_start: float = option(0.05, "first Langevin step size")
    step_end: float = option(0.005, "last Langevin step size")
    grad_margin: float = option(1.0, "gradient penalty margin M on the energy's action gradient")
    grad_penalty: float = option(1.0, "weight of the gradient penalty")
    bound_margin: float = option(0.05, "widen the training actions' box by this share of its size")


@METHODS.register("ebm_langevin")
class EBMLangevin(EnergyModel):
    """Implicit BC: an energy model whose counter-examples and samples come from Langevin MCMC."""

    Config = EBMLangevinConfig
    #: its gradient penalty differentiates the energies' gradient (a double backward)
    compiled_training = False

    def _step_sizes(self, n: int) -> list[float]:
        cfg = self.config
        return [cfg.step_end + (cfg.step_start - cfg.step_end) * (1 - i / max(n - 1, 1)) ** 2
                for i in range(n)]

    def langevin(self, ctx: torch.Tensor, a: torch.Tensor, steps: int, gen: torch.Generator) -> torch.Tensor:
        """Run the chain from a (B, K, D); gradients flow to the actions only."""
        ctx = ctx.detach()
        for lam in self._step_sizes(steps):
            a = a.detach().requires_grad_(True)
            with torch.enable_grad():
                grad = torch.autograd.grad(self.energies(ctx, a).sum(), a)[0]
            noise = torch.randn(a.shape, generator=gen) * self.config.noise_scale
            a = self.clip(a - lam * (0.5 * grad + noise))
        return a.detach()

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        # The gradient penalty differentiates through dE/da: the fused CPU attention kernel has no
        # double backward, the math kernel does.
        with sdpa_kernel(SDPBackend.MATH):
            return self._loss(obs, actions, gen)

    def _loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        cfg = self.config
        ctx = self.net.encode(obs)
        negatives = self.langevin(ctx, self.uniform((len(actions), cfg.counter_examples), gen),
                                  cfg.mcmc_steps, gen)
        negatives.requires_grad_(True)
        energy = self.energies(ctx, negatives)
        grad = torch.autograd.grad(energy.sum(), negatives, create_graph=True)[0]
        penalty = (grad.abs().amax(dim=-1) - cfg.grad_margin).clamp_min(0).pow(2).mean()
        return self.info_nce(ctx, actions, negatives.detach()) + cfg.grad_penalty * penalty

    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        cfg = self.config
        ctx = self.net.encode(obs)
        a = self.langevin(ctx, self.uniform((len(obs), n), gen), cfg.mcmc_steps + cfg.extra_sampling_steps,
                          gen)
        if sampler.select == "argmax":
            return self.read_out(a, self.energies(ctx, a), n, gen, sampler)
        return a

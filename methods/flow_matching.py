"""Flow matching over actions: conditional flow matching with straight paths (rectified flow; Lipman et al.
2023, Liu et al. 2023), beyond the paper.

A path runs from the action (t = 0) to Gaussian noise (t = 1) in a straight line, x_t = (1 - t) a + t z; the
network, the same timestep-conditioned heads as Diffusion BC's, learns the velocity dx/dt = z - a by
regression. Sampling integrates it back from pure noise with Euler steps, deterministic. Time lives on a grid
of ``n_timesteps`` points (tau = t * T, the integer timestep the heads embed); 2520 is a multiple of every
step count from 1 to 10, so each of those lands on the grid exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import torch

from harness.config import option
from harness.registry import METHODS
from methods.diffusion import DiffusionBC
from methods.nets import NetConfig
from methods.onnx_sampler import Step

MAX_STEPS = 10


@dataclass(frozen=True)
class FlowConfig(NetConfig):
    """The time grid of the velocity network."""

    n_timesteps: int = option(2520, "time grid: t = tau / n_timesteps (2520: every Euler step count "
                                    "1..10 lands on it)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_timesteps < MAX_STEPS:
            raise ValueError(f"n_timesteps must be at least {MAX_STEPS}, not {self.n_timesteps}")


@dataclass(frozen=True)
class FlowSampler:
    """Euler integration of the learned velocity from noise to an action."""

    steps: int = option(10, f"Euler steps from t = 1 (noise) to t = 0 (the action): 1 to {MAX_STEPS}")

    def __post_init__(self) -> None:
        if not 1 <= self.steps <= MAX_STEPS:
            raise ValueError(f"steps must be 1 to {MAX_STEPS}, not {self.steps}")


class EulerTimes:
    """The plans of Euler steps on a time grid of T points, as the (tau, coefficient, scale, sigma) steps
    Diffusion BC's denoiser runs: a <- (a - dt * v(a, tau)) * 1, no noise."""

    def __init__(self, T: int) -> None:
        self.T = T
        self._plans: dict[int, tuple[Step, ...]] = {}

    def plan(self, steps: int) -> tuple[Step, ...]:
        if steps not in self._plans:
            taus = [round(self.T * i / steps) for i in range(steps, -1, -1)]
            self._plans[steps] = tuple((t, (t - t_next) / self.T, 1.0, 0.0) for t, t_next in pairwise(taus))
        return self._plans[steps]


@METHODS.register("flow_matching")
class FlowMatching(DiffusionBC):
    """Regress the straight-path velocity from noise to the action; sample by Euler steps (1 to 10)."""

    Config = FlowConfig
    Sampler = FlowSampler

    def make_schedule(self) -> EulerTimes:
        """Straight paths: the times of Euler steps, no noise schedule."""
        return EulerTimes(self.config.n_timesteps)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        T = self.config.n_timesteps
        tau = torch.randint(1, T + 1, (len(actions),), generator=gen)
        t = (tau.to(actions.dtype) / T).unsqueeze(-1)
        z = torch.randn(actions.shape, generator=gen)
        x = (1 - t) * actions + t * z
        return ((self.net.head(self.context(obs, gen), x, tau) - (z - actions)) ** 2).mean()

    def plan(self, sampler: Any) -> tuple[Step, ...]:
        return self.schedule.plan(sampler.steps)

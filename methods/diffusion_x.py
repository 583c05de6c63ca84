"""Diffusion-X: Diffusion BC's trained model, sampled with M extra denoising steps at tau=1."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from harness.config import option
from harness.registry import METHODS
from methods.diffusion import DiffusionBC, DiffusionSampler


@dataclass(frozen=True)
class DiffusionXSampler(DiffusionSampler):
    """Algorithm 2 of the paper: M more steps at tau=1 pull samples into high-likelihood regions."""

    M: int = option(8, "extra denoising steps at tau=1 (the paper: 8 in the kitchen, 16 in the aim game)")


@METHODS.register("diffusion_x")
class DiffusionX(DiffusionBC):
    """Diffusion BC plus M extra denoising steps at tau=1 (shares diffusion_bc's training)."""

    Sampler = DiffusionXSampler
    trains_as: ClassVar[str] = "diffusion_bc"

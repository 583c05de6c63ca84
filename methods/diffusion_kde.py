"""Diffusion-KDE: draw many Diffusion BC samples, return the most likely under their Gaussian KDE."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from harness.config import option
from harness.registry import METHODS
from methods.diffusion import DiffusionBC, DiffusionSampler


@dataclass(frozen=True)
class DiffusionKDESampler(DiffusionSampler):
    """Algorithm 3 of the paper (scikit-learn KernelDensity, Gaussian kernel)."""

    kde_samples: int = option(100, "diffusion samples per returned action")


@METHODS.register("diffusion_kde")
class DiffusionKDE(DiffusionBC):
    """Diffusion BC samples filtered by a KDE: return the densest of 100 (shares diffusion_bc's training)."""

    Sampler = DiffusionKDESampler
    trains_as: ClassVar[str] = "diffusion_bc"

"""Built-in behaviour-cloning methods: one file each, registered in ``harness.registry.METHODS``."""

from methods import (  # noqa: F401  (registration)
    diffusion,
    diffusion_cfg,
    diffusion_kde,
    diffusion_x,
    discretised,
    ebm_dfo,
    ebm_langevin,
    flow_matching,
    kmeans,
    kmeans_residual,
    mean_var,
    mse,
)

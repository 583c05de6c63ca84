"""Built-in behaviour-cloning methods: one file each, registered in ``harness.registry.METHODS``."""

from methods import diffusion, mse  # noqa: F401  (registration)

"""The harness core: registry, specs, protocol, executors, tracking and the CLI.

Methods (``methods/``) and environments (``envs/``) plug in through the registries;
nothing here imports them by name except as the built-in packages to load.
"""

__version__ = "0.1.0"

"""The harness core: contracts (``api``), registries, specs, protocol, executor, job, tracking,
metrics, the report machinery and the CLI.

Methods (``methods/``) and environments (``envs/<name>/``, each with its suites and tables) plug in
through the registries of ``harness.registry``, which import them when first asked; the core
names no env and no method (``tests/unit/test_import_boundary.py``).
"""

__version__ = "0.1.0"

"""The Franka kitchen: env ``kitchen-v0`` (and ``kitchen-real-v0``), scripted demonstrator, datasets, importers.

Importing this package registers the envs; MuJoCo is imported only when a simulator is made.
"""

from envs.kitchen import env  # noqa: F401  (registers kitchen-v0, kitchen-real-v0)

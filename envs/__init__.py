"""Built-in environments. Importing this package registers them (``harness.registry.ENVS``).

Each environment module imports its heavy dependencies (MuJoCo) only when an env is made.
"""

from envs import claw, gridworld, kitchen  # noqa: F401  (registers claw-v0, gridworld-v0, kitchen-v0)

"""The single-step claw game of the paper's section 2 (``claw-v0``)."""

from envs.claw.env import SCENES, ClawEnv  # noqa: F401

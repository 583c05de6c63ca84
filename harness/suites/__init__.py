"""Built-in suites, as data. Importing this package registers them (``harness.registry.SUITES``)."""

from harness.suites import claw, gridworld, kitchen  # noqa: F401

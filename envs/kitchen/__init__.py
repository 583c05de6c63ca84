"""The Franka kitchen: envs ``kitchen-v0`` / ``kitchen-real-v0``, the scripted demonstrator, datasets
and importers (``harness data kitchen``), suites ``kitchen`` / ``kitchen-cfg``, their tables and figures.

MuJoCo is imported only when a simulator is made.
"""

"""Built-in environments: one folder each.

``envs/<name>/`` holds ``env.py`` (its envs, registered in ``harness.registry.ENVS``), its data
(``dataset.py``, importers), ``suite.py`` (its suites, ``SUITES``), ``report.py`` (its tables and
figures, ``REPORTS``) and ``paper/`` (the paper's numbers for those tables). The registries import
these modules when first asked; nothing here is imported by the core, and heavy dependencies
(MuJoCo) load only when a simulator is made.
"""

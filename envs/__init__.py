"""Built-in environments: one folder each.

``envs/<name>/`` holds ``env.py`` (its envs, registered in ``harness.registry.ENVS``), its data
(``dataset.py``, importers), ``suite.py`` (its suites, ``SUITES``), ``report.py`` (its tables and
figures, ``REPORTS``) and ``paper/`` (the paper's numbers for those tables). The registries import
these modules when first asked; nothing here is imported by the core, and heavy dependencies
(MuJoCo) load only when a simulator is made.
"""

import gymnasium

#: the envs this package offers as gymnasium envs (id -> entry point), registered with gymnasium on
#: ``import envs`` (or any ``import envs.<name>``), as ``gymnasium_robotics`` registers its own; the entry
#: point loads on ``make``
GYMNASIUM_ENVS = {"aim-v0": "envs.aim.game:AimGame"}


def register_gymnasium() -> None:
    """Register every env of ``GYMNASIUM_ENVS`` that gymnasium does not know yet."""
    for env_id, entry_point in GYMNASIUM_ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


register_gymnasium()

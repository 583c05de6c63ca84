"""The didactic CFG grid world: a guided categorical policy against the closed form, per w."""

from harness.registry import SUITES
from harness.specs import Budget, GridEntry, Suite

WEIGHTS = (0.0, 1.0, 2.0, 4.0, 8.0)

SUITES.add("gridworld-cfg", Suite(
    name="gridworld-cfg",
    env="gridworld-v0",
    description="the appendix's 4-state grid world: CFG-tilted policy at state 1, learnt vs closed form",
    grid=(GridEntry.of("discretised", ("mlp_sieve",), overrides={"n_bins": 3, "obs_dropout": 0.1},
                       samplers=[{"w": w} for w in WEIGHTS]),),
    budgets=(
        Budget(name="smoke", epochs=1, batch_size=256, lr=1e-3, max_steps=20, n_eval=2000, n_seeds=1),
        Budget(name="quick", epochs=10, batch_size=256, lr=1e-3, n_eval=20000, n_seeds=3),
        Budget(name="paper", epochs=30, batch_size=256, lr=1e-3, n_eval=20000, n_seeds=3),
    ),
    feeds=("gridworld_cfg",),
))

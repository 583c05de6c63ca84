"""The timing suite: every method x architecture of the kitchen grid, training and sampling times.

Each job trains its method for a few hundred optimiser steps at the kitchen's paper batch size (the
transformer's own batch), in float32 like every budget (``harness run --precision bfloat16`` times
bfloat16), and times sampling one action at batch 1 (``harness.api.Env`` ``timing-kitchen-v0``).
Sampling variants (Diffusion-X, Diffusion-KDE) share diffusion_bc's training, as in the paper's table.
The device is the run's (``harness run --suite timing --device cuda``).
"""

import dataclasses

from envs.kitchen.suite import KITCHEN
from harness.registry import SUITES
from harness.specs import Budget, CellRef, Changes, Claim, Compare, GridEntry, Suite, per_arch


def _timing_entry(entry: GridEntry) -> GridEntry:
    """A kitchen cell for timing: without the overrides that size its learning runs (the methods are timed
    as the paper's budget trains and samples them), except the smoke budget's cheap method and sampler
    settings (CI checks the pipeline, not the times)."""
    smoke = entry.changes_for("smoke")
    kept = Changes(method=smoke.method, sampler=smoke.sampler)
    return dataclasses.replace(entry, budget_overrides=(("smoke", kept),) if kept != Changes() else ())


GRID = tuple(_timing_entry(e) for e in KITCHEN.grid)
#: the transformer at the kitchen paper budget's own batch (and learning rate), as the kitchen suite has it
TRANSFORMER = {"transformer": {"lr": 5e-4, "batch_size": 1024}}

TIMING = SUITES.add("timing", Suite(
    name="timing",
    env="timing-kitchen-v0",
    description="training seconds per epoch and sampling ms per action (batch 1) of every kitchen "
                "cell, on the current device, beside the paper's CPU and V100 times",
    grid=GRID,
    budgets=(
        Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=6, n_eval=3, n_seeds=1),
        # the paper's kitchen batch, in float32; the first 10 steps and 5 sampling calls are not timed
        Budget(name="quick", epochs=500, batch_size=512, lr=1e-3, max_steps=60, n_eval=30, n_seeds=1),
        Budget(name="paper", epochs=500, batch_size=512, lr=1e-3, max_steps=200, n_eval=100, n_seeds=1),
    ),
    arch_budgets=per_arch({"quick": TRANSFORMER, "paper": TRANSFORMER}),
    feeds=("timing",),
    # the paper: "MSE samples at 666 Hz ... Diffusion BC at 16 Hz" (its CPU: 44.6 ms against 1.2 ms, 37x)
    claims=(Claim("C9", "Diffusion BC (T=50) samples an action 10-50x slower than MSE",
                  "Appendix, training and "
                  "sampling times; the kitchen section",
                  all_of=(Compare(CellRef("diffusion_bc", "mlp_sieve"), CellRef("mse", "mlp_sieve"),
                                  "sampling_ms_mean", ratio=(10.0, 50.0)),)),),
))

"""The claw suite: every method on the single-step claw game (the paper's section 2)."""

from harness.registry import SUITES
from harness.specs import Budget, GridEntry, Suite

ARCHS = ("basic_mlp", "mlp_sieve")

CLAW = SUITES.add("claw", Suite(
    name="claw",
    env="claw-v0",
    description="single-step claw game: 7 toy images, 2-D grab action, 20000 synthetic demonstrations",
    grid=(
        GridEntry.of("mse", ARCHS),
        GridEntry.of("diffusion_bc", ARCHS),
    ),
    budgets=(
        Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=8, max_train_examples=512,
               n_eval=64, n_seeds=2),
        # A laptop: about 1.5 minutes of one core per job (see the README for what it reaches).
        Budget(name="quick", epochs=40, batch_size=256, lr=3e-3, n_eval=500, n_seeds=3),
        # The paper's appendix: 100 epochs, batch 32, Adam, decaying lr from 1e-4.
        Budget(name="paper", epochs=100, batch_size=32, lr=1e-4, n_eval=1000, n_seeds=3),
    ),
    feeds=("claw_metrics", "claw_methods"),
))

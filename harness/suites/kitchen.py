"""The Franka kitchen suite: methods on the MuJoCo kitchen with the scripted demonstrations.

State observations (30-d) with a history of 2, 9-d joint-velocity actions, 100 rollouts of
280 steps per trained model (3 seeds). This issue's grid is mse and diffusion_bc on the MLP
sieve; the metrics issue adds the paper's other methods and tables.
"""

from harness.registry import SUITES
from harness.specs import Budget, GridEntry, Suite

SIEVE = ("mlp_sieve",)

KITCHEN = SUITES.add("kitchen", Suite(
    name="kitchen",
    env="kitchen-v0",
    description="Franka kitchen (MuJoCo, gymnasium-robotics): 7 tasks, 566 scripted demonstrations, 100 rollouts",
    grid=(
        # a regression converges in fewer steps than the diffusion model (measured: README)
        GridEntry.of("mse", SIEVE, budget_overrides={"quick": {"budget.max_steps": 20000}}),
        GridEntry.of("diffusion_bc", SIEVE),
    ),
    budgets=(
        Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=8, max_train_examples=2048,
               n_eval=4, n_seeds=1),
        # 2 cores, one thread per model: diffusion_bc 45000 steps (12-17 minutes; one seed at 20000
        # steps completed a task in 38% of 50 rollouts, at 45000 in 64%), mse 20000 (4-8 minutes);
        # 100 rollouts take 1-2 minutes per model. The whole grid: about 40 minutes with 2 workers.
        Budget(name="quick", epochs=100, batch_size=256, lr=1e-3, max_steps=45000, n_eval=100, n_seeds=3),
        # The paper's appendix: 100 epochs, batch 32, Adam, decaying lr from 1e-4.
        Budget(name="paper", epochs=100, batch_size=32, lr=1e-4, n_eval=100, n_seeds=3),
    ),
    feeds=("kitchen_tasks",),
))

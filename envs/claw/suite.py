"""The claw suite: every method on the single-step claw game (the paper's section 2 and appendix).

Diffusion BC, Diffusion-X (M = 8, 32) and Diffusion-KDE are sampling schemes of one trained
diffusion model per (architecture, seed); the CFG weights share one model trained with
observation dropout. The energy models' training cost grows with their counter-examples
and MCMC steps, so at the quick budget they run with fewer (listed under each table).
"""

from harness.registry import SUITES
from harness.specs import AnyOf, Budget, CellRef, Changes, Claim, Compare, GridEntry, Suite

BOTH = ("basic_mlp", "mlp_sieve")
SIEVE = ("mlp_sieve",)
CFG_WEIGHTS = (0.0, 1.0, 2.0, 4.0, 8.0)
#: the one-step baselines fit the claw in a quarter of the diffusion methods' epochs at `quick`
SHORT = {"quick": Changes.of(budget={"epochs": 5})}
#: the diffusion methods (and flow matching) train at a lower lr at `quick`: at its 20 epochs diffusion_bc
#: grabs a toy more often at 1e-3 than at the budget's 3e-3 (docs/suites/claw.md)
LOWER_LR = Changes.of(budget={"lr": 1e-3})
#: the claw's methods that are not diffusion
BASELINES = ("mse", "mean_var", "discretised", "kmeans", "kmeans_residual", "ebm_dfo", "ebm_langevin")


def _claims() -> tuple[Claim, ...]:
    """The claw's claims (section 2, Figure 1): only diffusion both covers every toy and grabs on a toy, and
    the claw half of C7 (energy models work here)."""
    def on_sieve(method: str) -> CellRef:
        return CellRef(method, "mlp_sieve")

    diffusion = on_sieve("diffusion_bc")
    return (
        Claim("C8", "Only diffusion covers every toy without off-support grabs: Diffusion BC beats each "
              "baseline on toy coverage or on grabs on a toy", "Section 2; Figure 1 (the claw machine)",
              all_of=tuple(AnyOf((Compare(diffusion, on_sieve(b), "mode_coverage"),
                                  Compare(diffusion, on_sieve(b), "valid_share"))) for b in BASELINES)),
        Claim("C7", "EBM-DFO works on the claw (its half of: EBM-DFO fails in the kitchen but works on "
              "the claw): it covers more toys than MSE", "Section 2; the kitchen section",
              all_of=(Compare(on_sieve("ebm_dfo"), on_sieve("mse"), "mode_coverage"),)),
    )


CLAW = SUITES.add("claw", Suite(
    name="claw",
    env="claw-v0",
    description="single-step claw game: 7 toy images, 2-D grab action, 20000 synthetic demonstrations",
    grid=(
        GridEntry.of("mse", BOTH, budget_overrides=SHORT),
        GridEntry.of("mean_var", SIEVE, budget_overrides=SHORT),
        GridEntry.of("discretised", SIEVE, budget_overrides=SHORT),
        GridEntry.of("kmeans", SIEVE, overrides={"n_clusters": 10}, budget_overrides=SHORT),
        GridEntry.of("kmeans_residual", SIEVE, overrides={"n_clusters": 10}, budget_overrides=SHORT),
        GridEntry.of("ebm_dfo", SIEVE, budget_overrides={
            "smoke": Changes.of(method={"counter_examples": 16, "inference_samples": 1000}),
            "quick": Changes.of(method={"counter_examples": 16, "inference_samples": 4096},
                                budget={"max_steps": 300})}),
        GridEntry.of("ebm_langevin", SIEVE, budget_overrides={
            "smoke": Changes.of(method={"counter_examples": 4, "mcmc_steps": 5, "extra_sampling_steps": 5}),
            "quick": Changes.of(method={"counter_examples": 8, "mcmc_steps": 10, "extra_sampling_steps": 40},
                                budget={"max_steps": 60})}),
        # beside the paper's sampler, the deterministic DDIM sampler of the same model (Song et al. 2021)
        GridEntry.of("diffusion_bc", BOTH, samplers=[{}, {"scheme": "ddim", "steps": 10}],
                     budget_overrides={"quick": LOWER_LR}),
        GridEntry.of("diffusion_x", SIEVE, samplers=[{"M": 8}, {"M": 32}],
                     budget_overrides={"quick": LOWER_LR}),
        # 100 diffusion samples per returned action: fewer returned actions per image keep it cheap
        GridEntry.of("diffusion_kde", SIEVE, budget_overrides={
            "quick": LOWER_LR | Changes.of(budget={"n_eval": 30}),
            "smoke": Changes.of(budget={"n_eval": 16})}),
        GridEntry.of("diffusion_cfg", SIEVE, samplers=[{"w": w} for w in CFG_WEIGHTS],
                     budget_overrides={"quick": LOWER_LR}),
        # beyond the paper: flow matching, Euler sampling with few steps
        GridEntry.of("flow_matching", SIEVE, samplers=[{"steps": 2}, {"steps": 10}],
                     budget_overrides={"quick": LOWER_LR}),
    ),
    budgets=(
        Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=8, max_train_examples=512,
               n_eval=64, n_seeds=2),
        # A coffee break's budget: `make run` in under 20 minutes on 2 cores (docs/suites/claw.md)
        Budget(name="quick", epochs=20, batch_size=256, lr=3e-3, n_eval=500, n_seeds=3),
        # The paper's appendix: 100 epochs, batch 32, Adam, decaying lr from 1e-4.
        Budget(name="paper", epochs=100, batch_size=32, lr=1e-4, n_eval=1000, n_seeds=3),
    ),
    feeds=("claw_metrics", "claw_methods", "claw_full", "claw_sampling", "claw_cfg", "claw_energy"),
    claims=_claims(),
))

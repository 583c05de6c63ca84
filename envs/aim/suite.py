"""The aim suite: the paper's video-game grid on the open aim game (``aim-v0``), from pixels.

Both of the paper's observation encoders (the 6-layer CNN over the stacked frames, ResNet-18 per frame)
with mse (click by cross-entropy), discretised (20 bins a dimension), kmeans_residual (K=64), ebm_dfo,
diffusion_bc (T=20) and diffusion_x (M=16, sampling diffusion_bc's model), all on the MLP sieve (the
paper: the fastest to sample at the game's fixed rate). Three seeds; each trained model plays
``n_eval`` episodes of 30 game seconds at the fixed rate (envs/aim/env.py).

Budgets: ``smoke`` a pipeline check; ``quick`` sized for this 2-core CPU (docs/suites/aim.md); ``paper`` the
paper's appendix: the CNN 500 epochs with cosine decay from lr 1e-4, tested at 250 and 500 epochs; the
ResNet a fixed lr 1e-4 for 100 epochs, tested every 20 (the table reports each run's final point; the
curve holds the others). Batch 512 (the paper is silent; its kitchen MLP batch). 60 evaluation
episodes (30 minutes of play, as the paper's three rollouts of 10 minutes).
"""

from harness.registry import SUITES
from harness.specs import Budget, CellRef, Changes, Claim, Compare, GridEntry, Suite

SIEVE = ("mlp_sieve",)
ENCODERS = ("cnn", "resnet18")
METHODS = ("mse", "discretised", "kmeans_residual", "ebm_dfo", "diffusion_bc", "diffusion_x")
#: the paper's diffusion settings for the game: T = 20 (Diffusion-X: M = 16)
DIFFUSION = {"n_timesteps": 20}
#: passes over the 45,000 tuples at the ``long`` budget
LONG_EPOCHS = 10


def _budgets() -> tuple[Budget, ...]:
    return (
        Budget(name="smoke", epochs=1, batch_size=16, lr=1e-4, max_steps=3, max_train_examples=256, n_eval=1,
               n_seeds=1),
        Budget(name="quick", epochs=20, batch_size=64, lr=3e-4, max_steps=600, n_eval=8, n_seeds=3),
        # several epochs of the CNN rows, a few hours of 2 cores: the paper's lr, schedule, evaluation and
        # test at half way, at batch 64 (a CNN sample costs less there than at 512 on these CPUs)
        Budget(name="long", epochs=LONG_EPOCHS, batch_size=64, lr=1e-4, lr_schedule="cosine", n_eval=60,
               n_seeds=3, eval_fractions=(0.5,)),
        Budget(name="paper", epochs=500, batch_size=512, lr=1e-4, lr_schedule="cosine", n_eval=60, n_seeds=3,
               eval_fractions=(0.5,)),
    )


def _entry(method: str, encoder: str) -> GridEntry:
    overrides = DIFFUSION if method.startswith("diffusion") else {}
    budget: dict[str, Changes] = {}
    if encoder == "resnet18":
        # ResNet-18 costs about 30x the CNN a window: fewer steps at quick; the paper's fixed lr 1e-4,
        # 100 epochs, tested every 20
        budget = {"quick": Changes.of(budget={"max_steps": 150}),
                  "paper": Changes.of(budget={"epochs": 100, "lr_schedule": "constant",
                                              "eval_fractions": (0.2, 0.4, 0.6, 0.8)})}
    if method == "ebm_dfo":  # every counter-example and candidate is a head call (docs/suites/aim.md)
        fewer = Changes.of(method={"counter_examples": 64, "inference_samples": 2048})
        budget = {**budget, "smoke": Changes.of(method={"counter_examples": 4, "inference_samples": 32}),
                  "quick": budget.get("quick", Changes()) | fewer,
                  # a minute an episode at 2048 candidates: evaluated once, at the end
                  "long": fewer | Changes.of(budget={"eval_fractions": ()})}
    samplers = [{"M": 16}] if method == "diffusion_x" else None
    # ResNet-18 at several epochs is beyond a 2-core CPU's few hours: the CNN rows only at ``long``
    budgets = ("smoke", "quick", "paper") if encoder == "resnet18" else ()
    return GridEntry.of(method, SIEVE, overrides=overrides, samplers=samplers, budget_overrides=budget,
                        encoder=encoder, budgets=budgets)


AIM = SUITES.add("aim", Suite(
    name="aim",
    env="aim-v0",
    description="Aim game from pixels (the paper's CSGO stand-in): 45,000 scripted human-like tuples, "
                "fixed-rate play at 8 Hz, both encoders",
    grid=tuple(_entry(m, e) for e in ENCODERS for m in METHODS),
    budgets=_budgets(),
    feeds=("aim_main", "aim_paper", "aim_episode_figure"),
    claims=(Claim("C10", "Diffusion-X scores highest on the video game, with either encoder",
                  "Table 3 (CSGO)",
                  all_of=tuple(Compare(CellRef("diffusion_x", "mlp_sieve", (("M", 16),), enc),
                                       CellRef(m, "mlp_sieve", None, enc), "kills_per_minute")
                               for enc in ENCODERS for m in METHODS if m != "diffusion_x")),),
))

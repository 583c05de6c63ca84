"""The Franka kitchen suites: the paper's robotic-control grid and its guidance sweep.

State observations (30-d) with a history of 2, 9-d joint-velocity actions, 100 rollouts of
280 steps per trained model (3 seeds), scored against the demonstrations (envs/kitchen/scoring.py).

``kitchen`` is the paper's main table: the three diffusion samplers on every architecture
(Diffusion-X and Diffusion-KDE sample diffusion_bc's trained model), and mse, discretised,
kmeans, kmeans_residual on the MLP sieve and the transformer, ebm_dfo on the sieve.
``kitchen-cfg`` trains diffusion with observation dropout 0.1 and samples it at w = 0, 1, 4, 8;
``kitchen-dart`` trains mse and diffusion on DART demonstrations (``kitchen-dart-v0``).
``kitchen-cost`` samples the ``kitchen`` suite's trained diffusion model (MLP sieve) every cheaper or
costlier way, T in {10, 20, 50}, DDIM in {5, 10, 20} steps, Diffusion-X M in {4, 8, 16}, Diffusion-KDE with
{4, 16, 100} samples, beside them mse and flow matching (trained here: Euler sampling in {1, 2, 5, 10} steps),
and times each at batch 1: the cost-against-quality figure. ``kitchen-ablate`` is the diffusion study
(docs/suites/kitchen.md, "Why diffusion lags on the kitchen"): diffusion_bc on the MLP sieve with one factor
changed at a time from the paper's setting, mse and kmeans_residual with the factors that apply to them.

The quick budget is sized so the whole ``kitchen`` grid runs on a 2-core machine in under two
hours (docs/suites/kitchen.md): the same 4000 optimiser steps for every method, except the energy
model and Diffusion-KDE, whose costs grow with their sample counts (listed under each table).
"""

import dataclasses
import itertools

from harness.registry import SUITES
from harness.specs import Budget, CellRef, Changes, Claim, Compare, GridEntry, Suite, per_arch

ALL = ("basic_mlp", "mlp_sieve", "transformer")
SIEVE_TF = ("mlp_sieve", "transformer")
SIEVE = ("mlp_sieve",)
CFG_WEIGHTS = (0.0, 1.0, 4.0, 8.0)


def _budgets() -> tuple[Budget, ...]:
    return (
        Budget(name="smoke", epochs=1, batch_size=64, lr=1e-3, max_steps=8, max_train_examples=2048,
               n_eval=4, n_seeds=1),
        # 2 cores, one thread per model: 4000 steps take about 1 minute for an MLP, 3 for the
        # transformer; 100 rollouts take 1-2 minutes (more for the samplers that draw many samples).
        Budget(name="quick", epochs=100, batch_size=256, lr=1e-3, max_steps=4000, n_eval=100, n_seeds=3),
        # The paper's kitchen appendix: 500 epochs, cosine decay; MLPs lr 1e-3 at batch 512 (the
        # transformer's lr 5e-4 at batch 1024: TRANSFORMER_PAPER; K-Means+residual: a fixed lr 1e-4).
        # float32, as every budget (bfloat16: harness run --precision, harness/precision.py)
        # learning curves: also evaluated after 1/16, 1/8, 1/4 and 1/2 of the steps
        Budget(name="paper", epochs=500, batch_size=512, lr=1e-3, lr_schedule="cosine", n_eval=100, n_seeds=3,
               eval_fractions=(0.0625, 0.125, 0.25, 0.5)),
    )


#: the paper's transformer budget in the kitchen (appendix: "transformer models used a learning rate
#: of 5e-4 and batchsize of 1024")
TRANSFORMER_PAPER = per_arch({"paper": {"transformer": {"lr": 5e-4, "batch_size": 1024}}})


DIFFUSION = ("diffusion_bc", "diffusion_x", "diffusion_kde")
BASELINES = ("mse", "discretised", "kmeans", "kmeans_residual")

#: where the paper is silent, the action scaling of the kitchen's diffusion methods (and of flow matching,
#: whose samples also start from noise): the diffusion study's choice. kitchen-ablate at quick, 3 seeds:
#: min-max into [-1, 1] gave 2.12 tasks per rollout and 0.13 Tasks>=4 against z-scored actions' 0.60 and
#: 0.00, its first task at step 74 against 184 (docs/suites/kitchen.md). The other methods keep the
#: harness's z-score (not measured against it); the KDE width (0.4) is in these units
SCALED = (*DIFFUSION, "diffusion_cfg", "flow_matching")
PAPER_SCALING = {"action_scaling": "minmax"}


def scaled(entry: GridEntry) -> GridEntry:
    """``entry`` with ``PAPER_SCALING`` under its own overrides where its method is one of ``SCALED``."""
    if entry.method not in SCALED:
        return entry
    return entry.with_overrides({**PAPER_SCALING, **dict(entry.overrides)})


def _claims() -> tuple[Claim, ...]:
    """The paper's kitchen claims (Table 1 and its text), as comparisons of cells."""
    def cmp(a: str, b: str, arch: str, metric: str, better: str = "higher") -> Compare:
        return Compare(CellRef(a, arch), CellRef(b, arch), metric, better)

    others = ("mse", "discretised", "kmeans", "kmeans_residual", "diffusion_bc", "diffusion_x")
    return (
        Claim("C1", "Every diffusion variant completes 4 tasks more often than every baseline, within each "
              "architecture", "Table 1; the kitchen section",
              all_of=tuple([cmp(d, b, arch, "tasks_ge_4") for arch in SIEVE_TF for d in DIFFUSION
                            for b in BASELINES]
                           + [cmp(d, "ebm_dfo", "mlp_sieve", "tasks_ge_4") for d in DIFFUSION])),
        Claim("C2", "Diffusion BC completes 4 tasks less often than Diffusion-X and Diffusion-KDE", "Table 1",
              all_of=tuple(cmp(v, "diffusion_bc", arch, "tasks_ge_4") for arch in ALL
                           for v in DIFFUSION[1:])),
        Claim("C3", "Diffusion-KDE has the highest density but not the highest coverage",
              "Table 1; the kitchen section",
              all_of=tuple(cmp("diffusion_kde", o, "mlp_sieve", "density") for o in others),
              any_of=tuple(cmp(o, "diffusion_kde", "mlp_sieve", "coverage") for o in others)),
        Claim("C4", "For diffusion, the MLP sieve completes 4 tasks more often than the basic MLP, and the "
              "transformer more often than the sieve", "Table 1; the kitchen section",
              all_of=tuple(Compare(CellRef(d, better), CellRef(d, worse), "tasks_ge_4") for d in DIFFUSION
                           for better, worse in (("mlp_sieve", "basic_mlp"), ("transformer", "mlp_sieve")))),
        Claim("C7", "EBM-DFO fails in the kitchen (its half of: EBM-DFO fails in the kitchen but works on "
              "the claw): it completes 4 tasks less often than MSE", "Table 1; the kitchen section",
              all_of=(cmp("mse", "ebm_dfo", "mlp_sieve", "tasks_ge_4"),)),
        Claim("C6", "Discretised completes 4 tasks less often than MSE, and K-Means (near 0) less often than "
              "discretised", "Table 1",
              all_of=tuple(c for arch in SIEVE_TF for c in (cmp("mse", "discretised", arch, "tasks_ge_4"),
                                                            cmp("discretised", "kmeans", arch,
                                                                "tasks_ge_4")))),
    )


def _cfg_claims() -> tuple[Claim, ...]:
    """The guidance table's claim: a larger weight completes 4 tasks less often and opens with the bottom
    burner (the demonstrations' rarest first task) more often."""
    def at(w: float) -> CellRef:
        return CellRef("diffusion_cfg", "mlp_sieve", (("w", w),))

    pairs = list(itertools.pairwise(CFG_WEIGHTS))
    return (Claim("C5", "As the guidance weight grows, Tasks>=4 falls and bottom-burner-first rises",
                  "Table 2 (guidance); the kitchen section",
                  all_of=tuple([Compare(at(lo), at(hi), "tasks_ge_4") for lo, hi in pairs]
                               + [Compare(at(hi), at(lo), "first/bottom burner") for lo, hi in pairs])),)


KITCHEN = SUITES.add("kitchen", Suite(
    name="kitchen",
    env="kitchen-v0",
    description="Franka kitchen (MuJoCo, gymnasium-robotics): 7 tasks, 566 scripted demonstrations, 100 "
                "rollouts",
    grid=tuple(scaled(e) for e in (
        # at smoke, mse (the cheapest to sample) also evaluates half-way, so that CI draws the learning curves
        GridEntry.of("mse", SIEVE_TF,
                     budget_overrides={"smoke": Changes.of(budget={"eval_fractions": (0.5,)})}),
        GridEntry.of("discretised", SIEVE_TF),
        GridEntry.of("kmeans", SIEVE_TF),
        # the paper's best K-Means+residual setting: "a fixed learning rate of 1e-4, with K=64"
        GridEntry.of("kmeans_residual", SIEVE_TF, budget_overrides={
            "paper": Changes.of(budget={"lr": 1e-4, "lr_schedule": "constant"})}),
        # every counter-example and inference candidate is a forward pass of the head: at the paper's 256 /
        # 16000 a training step is 16 s and an evaluation about 13 h of one CPU core (docs/results.md), a
        # GPU's work. At paper it runs as the paper ran it: once (one seed), evaluated at the end
        GridEntry.of("ebm_dfo", SIEVE, budget_overrides={
            "smoke": Changes.of(method={"counter_examples": 4, "inference_samples": 32}),
            "quick": Changes.of(method={"counter_examples": 8, "inference_samples": 64},
                                budget={"max_steps": 1000, "n_seeds": 1}),
            "paper": Changes.of(budget={"n_seeds": 1, "eval_fractions": ()})}),
        GridEntry.of("diffusion_bc", ALL),
        GridEntry.of("diffusion_x", ALL),
        # 100 diffusion samples per action cost 100 diffusion rollouts: 4 at quick; at paper it is
        # evaluated once, at the end (an evaluation is about an hour of one core), not at the
        # learning-curve points of the model it shares
        GridEntry.of("diffusion_kde", ALL, budget_overrides={
            "smoke": Changes.of(sampler={"kde_samples": 2}),
            "quick": Changes.of(sampler={"kde_samples": 4}),
            "paper": Changes.of(budget={"eval_fractions": ()})}),
    )),
    budgets=_budgets(),
    arch_budgets=TRANSFORMER_PAPER,
    feeds=("kitchen_main", "kitchen_tasks", "kitchen_time", "kitchen_time_figure", "kitchen_actions_figure",
           "kitchen_paper", "kitchen_learning_curves"),
    claims=_claims(),
))

#: the cost-against-quality samplers of one trained diffusion model: (method, sampler options)
COST_SAMPLERS = (("diffusion_bc", ({"steps": 10}, {"steps": 20}, {},
                                   *({"scheme": "ddim", "steps": n} for n in (5, 10, 20)))),
                 ("diffusion_x", ({"M": 4}, {"M": 8}, {"M": 16})),
                 ("diffusion_kde", ({"kde_samples": 4}, {"kde_samples": 16}, {"kde_samples": 100})),
                 ("flow_matching", tuple({"steps": n} for n in (1, 2, 5, 10))))


def _cost_budgets() -> tuple[Budget, ...]:
    """The kitchen's budgets (the same training, so the same models) with one seed and no learning curves;
    one rollout at smoke (100 samples per action cost 100 diffusion rollouts)."""
    import dataclasses

    return tuple(dataclasses.replace(b, n_seeds=1, eval_fractions=(),
                                     n_eval=1 if b.name == "smoke" else b.n_eval)
                 for b in _budgets())


KITCHEN_COST = SUITES.add("kitchen-cost", Suite(
    name="kitchen-cost",
    env="kitchen-v0",
    description="Franka kitchen: what each sampler of one trained diffusion model (MLP sieve) costs per "
                "action and buys; the kitchen suite's stored models are loaded, not trained again",
    grid=tuple(scaled(e) for e in (GridEntry.of("mse", SIEVE),
                                   *(GridEntry.of(method, SIEVE, samplers=list(samplers))
                                     for method, samplers in COST_SAMPLERS))),
    budgets=_cost_budgets(),
    trains_with="kitchen",
    time_actions=100,
    feeds=("kitchen_cost_quality",),
))

KITCHEN_CFG = SUITES.add("kitchen-cfg", Suite(
    name="kitchen-cfg",
    env="kitchen-v0",
    description="Franka kitchen: diffusion (MLP sieve) trained with observation dropout 0.1, guidance w = "
                "0, 1, 4, 8",
    grid=(scaled(GridEntry.of("diffusion_cfg", SIEVE, overrides={"obs_dropout": 0.1},
                              samplers=[{"w": w} for w in CFG_WEIGHTS])),),
    budgets=_budgets(),
    arch_budgets=TRANSFORMER_PAPER,
    feeds=("kitchen_cfg", "kitchen_learning_curves"),
    claims=_cfg_claims(),
))

#: ``kitchen-tuned``: the diffusion study's departure from what the paper states (its schedule, "beta linearly
#: decaying in [1e-4, 0.02]" over T = 50), a named variant beside ``paper``, never a change of it. The study
#: (docs/suites/kitchen.md, kitchen-ablate at quick, 3 seeds) gave the squared cosine to alpha_bar_T near 0
#: over the same 50 steps 2.43 tasks per rollout and 0.25 Tasks>=4 against the paper schedule's 0.60 and 0.00,
#: the best of its confirmed rows
TUNED = {"schedule": "cosine"}


def _tuned(entry: GridEntry) -> GridEntry:
    """A kitchen diffusion entry on the MLP sieve with the ``TUNED`` changes over its own overrides."""
    return dataclasses.replace(entry, archs=SIEVE).with_overrides({**dict(entry.overrides), **TUNED})


KITCHEN_TUNED = SUITES.add("kitchen-tuned", Suite(
    name="kitchen-tuned",
    env="kitchen-v0",
    description="Franka kitchen: the diffusion methods (MLP sieve) with the diffusion study's schedule "
                "(squared cosine over T = 50), a named variant to set beside the paper's setting in "
                "`kitchen`",
    grid=tuple(_tuned(e) for e in KITCHEN.grid if e.method in DIFFUSION),
    budgets=_budgets(),
    feeds=("kitchen_main", "kitchen_tasks", "kitchen_learning_curves"),
))


KITCHEN_DART = SUITES.add("kitchen-dart", Suite(
    name="kitchen-dart",
    env="kitchen-dart-v0",
    description="Franka kitchen on DART demonstrations (noise on the executed actions, clean labels): "
                "mse and diffusion on the MLP sieve, to set beside the same cells of `kitchen`",
    grid=tuple(scaled(e) for e in (
        GridEntry.of("mse", SIEVE, budget_overrides={"smoke": Changes.of(budget={"eval_fractions": (0.5,)})}),
        GridEntry.of("diffusion_bc", SIEVE),
        GridEntry.of("diffusion_x", SIEVE))),
    budgets=_budgets(),
    feeds=("kitchen_main", "kitchen_tasks", "kitchen_learning_curves"),
))


#: the diffusion study's screen: (method, the factor's method-config changes, its budget changes); the first
#: row of each method is its paper setting
ABLATION = (
    ("diffusion_bc", {}, {}),
    ("diffusion_bc", {"action_scaling": "none"}, {}),
    ("diffusion_bc", {"action_scaling": "box01"}, {}),
    ("diffusion_bc", {"action_scaling": "minmax"}, {}),
    ("diffusion_bc", {"beta_max": 0.2}, {}),
    ("diffusion_bc", {"schedule": "cosine"}, {}),
    ("diffusion_bc", {"schedule": "cosine", "n_timesteps": 100}, {}),
    ("diffusion_bc", {"ema_decay": 0.999}, {}),
    ("diffusion_bc", {"prediction": "action"}, {}),
    ("diffusion_bc", {}, {"lr": 1e-4, "lr_schedule": "constant"}),
    ("diffusion_bc", {}, {"length": 2}),  # twice the budget's steps (ablation_entries)
    ("diffusion_bc", {"schedule": "cosine", "action_scaling": "minmax"}, {}),  # the best two together
    ("mse", {}, {}),
    ("mse", {"ema_decay": 0.999}, {}),
    ("mse", {}, {"lr": 1e-4, "lr_schedule": "constant"}),
    ("mse", {}, {"length": 2}),
    ("kmeans_residual", {}, {"lr": 1e-4, "lr_schedule": "constant"}),  # its paper setting
    ("kmeans_residual", {"ema_decay": 0.999}, {"lr": 1e-4, "lr_schedule": "constant"}),
    ("kmeans_residual", {}, {}),  # the others' lr 1e-3, cosine
    ("kmeans_residual", {}, {"lr": 1e-4, "lr_schedule": "constant", "length": 2}),
)


#: the rows the screen confirms at 3 seeds under ``quick``: the baseline, the two best of the first half
#: (tasks per rollout and Tasks>=4 at 1 seed: beta_max 0.2 2.23 and 0.15, the squared cosine 2.16 and 0.24),
#: and min-max scaling, the best scaling under the paper's own schedule (1.95 and 0.09), which decides the
#: action scaling of ``paper`` (the paper does not give one)
CONFIRMED = (("diffusion_bc", {}), ("diffusion_bc", {"action_scaling": "minmax"}),
             ("diffusion_bc", {"beta_max": 0.2}), ("diffusion_bc", {"schedule": "cosine"}))


#: a method's paper setting where it departs from the suite's budget (the first row of its ``ABLATION``)
ABLATION_PAPER = {"kmeans_residual": {"lr": 1e-4, "lr_schedule": "constant"}}


def _ablate_budgets() -> tuple[Budget, ...]:
    """smoke (CI); quick: the screen, 1 seed, 15,000 steps of 512 (59 epochs, about 3 hours for the grid on 2
    cores in float32); paper: the kitchen's paper budget, for the rows confirmed at 3 seeds."""
    smoke, _, paper = _budgets()
    return (dataclasses.replace(smoke, eval_fractions=(0.5,)),
            Budget(name="quick", epochs=500, batch_size=512, lr=1e-3, lr_schedule="cosine", max_steps=15_000,
                   n_eval=100, n_seeds=1, eval_fractions=(0.25, 0.5)),
            paper)


def ablation_entries() -> tuple[GridEntry, ...]:
    """The screen's grid entries; a "length" factor k becomes k times each budget's epochs and step cap; the
    ``CONFIRMED`` rows run 3 seeds under ``quick`` (their seed 0 is the screen's run)."""
    entries = []
    for method, config, budget in ABLATION:
        per_budget = {}
        for b in _ablate_budgets():
            changes = {k: v for k, v in budget.items() if k != "length"}
            if "length" in budget:
                changes["epochs"] = b.epochs * budget["length"]
                if b.max_steps:
                    changes["max_steps"] = b.max_steps * budget["length"]
            if changes:
                per_budget[b.name] = Changes.of(budget=changes)
        confirmed = not budget and (method, config) in CONFIRMED
        entries.append(GridEntry.of(method, SIEVE, overrides=config or None,
                                    budget_overrides=per_budget or None,
                                    seeds={"quick": 3} if confirmed else None))
    return tuple(entries)


KITCHEN_ABLATE = SUITES.add("kitchen-ablate", Suite(
    name="kitchen-ablate",
    env="kitchen-v0",
    description="Franka kitchen: why diffusion lags, one factor changed at a time from the paper's setting "
                "(diffusion_bc, mse, kmeans_residual on the MLP sieve)",
    grid=ablation_entries(),
    budgets=_ablate_budgets(),
    feeds=("kitchen_ablation", "kitchen_ablation_curves"),
))

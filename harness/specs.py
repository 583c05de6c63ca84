"""Frozen specs: budgets, suites and jobs.

A suite is data: an environment, a grid of method x architecture x sampler options,
the budgets it can run under, and the reports it feeds. The protocol expands it into
``JobSpec``s whose ids are deterministic, readable strings that parse back.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

from harness.config import option, stable_hash

BUDGET_NAMES = ("smoke", "quick", "long", "paper")
PRECISIONS = ("float32", "bfloat16")
SEP = "__"


@dataclass(frozen=True)
class Budget:
    """The training and evaluation cost of every job of a suite, identical across methods."""

    name: str = option("quick", "budget name: smoke (CI), quick (a laptop), long (a few hours of a 2-core "
                                "CPU, where a suite has one) or paper (the paper's settings)")
    epochs: int = option(10, "passes over the training set")
    batch_size: int = option(32, "examples per optimiser step")
    lr: float = option(1e-4, "initial Adam learning rate")
    lr_schedule: str = option("cosine", "learning-rate schedule over all steps: cosine or constant")
    max_steps: int = option(0, "stop after this many optimiser steps (0: no cap)")
    max_train_examples: int = option(0, "train on a fixed-seed subset of this size (0: all demonstrations)")
    n_eval: int = option(100, "evaluation size: samples per observation (single-step envs) or rollouts")
    n_seeds: int = option(3, "training seeds of the protocol")
    precision: str = option("float32", "float32, or bfloat16: autocast around the forward pass and loss only "
                                       "(the optimiser step stays float32)")
    eval_fractions: tuple[float, ...] = option((), "learning curves: also evaluate the model after these "
                                                   "fractions of its training steps (e.g. 0.0625, 0.125, "
                                                   "0.25, 0.5)")

    def __post_init__(self) -> None:
        if self.name not in BUDGET_NAMES:
            raise ValueError(f"unknown budget {self.name!r}; valid budgets: {', '.join(BUDGET_NAMES)}")
        if self.lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"budget {self.name}: lr_schedule must be cosine or constant, not "
                             f"{self.lr_schedule!r}")
        if (not all(0 < f < 1 for f in self.eval_fractions)
                or list(self.eval_fractions) != sorted(self.eval_fractions)):
            raise ValueError(f"budget {self.name}: eval_fractions must increase within (0, 1), not "
                             f"{self.eval_fractions}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"budget {self.name}: precision must be one of {', '.join(PRECISIONS)}, "
                             f"not {self.precision!r}")


def budget_of(config: dict[str, Any]) -> Budget:
    """A budget from its recorded dict (lists back to tuples)."""
    return Budget(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items()})


def _freeze(d: dict[str, Any] | tuple | None) -> tuple[tuple[str, Any], ...]:
    if d is None:
        return ()
    items = d.items() if isinstance(d, dict) else d
    return tuple(sorted((str(k), v) for k, v in items))


@dataclass(frozen=True)
class Changes:
    """What a grid entry changes under one budget: fields of its method's config, of the budget, and sampler
    options merged into every sampler variant (so they show in the job id and the table label). Each is
    checked like the field it sets; recorded with every run; reports list them under their tables."""

    method: tuple[tuple[str, Any], ...] = ()
    budget: tuple[tuple[str, Any], ...] = ()
    sampler: tuple[tuple[str, Any], ...] = ()

    @staticmethod
    def of(method: dict[str, Any] | None = None, budget: dict[str, Any] | None = None,
           sampler: dict[str, Any] | None = None) -> Changes:
        return Changes(_freeze(method), _freeze(budget), _freeze(sampler))

    def __or__(self, other: Changes) -> Changes:
        """These changes, then ``other``'s (which win on a field both set)."""
        return Changes.of({**dict(self.method), **dict(other.method)},
                          {**dict(self.budget), **dict(other.budget)},
                          {**dict(self.sampler), **dict(other.sampler)})


#: an entry's changes under a budget it does not name
NO_CHANGES = Changes()


def steps_per_epoch(n: int, budget: Budget) -> int:
    """The batches of an epoch over ``n`` examples under ``budget`` (the last one short)."""
    return math.ceil(n / min(budget.batch_size, n))


def planned_steps(n: int, budget: Budget) -> int:
    """The optimiser steps a training on ``n`` examples takes under ``budget``: its epochs of batches (the
    last one short), capped at ``max_steps`` where it has one."""
    total = budget.epochs * steps_per_epoch(n, budget)
    return min(total, budget.max_steps) if budget.max_steps else total


@dataclass(frozen=True)
class GridEntry:
    """One method of a suite, on some architectures, with config overrides and sampler variants."""

    method: str
    archs: tuple[str, ...]
    overrides: tuple[tuple[str, Any], ...] = ()
    samplers: tuple[tuple[tuple[str, Any], ...], ...] = ((),)
    #: per budget name, the :class:`Changes` that apply under that budget only (e.g. fewer
    #: counter-examples and steps for an energy model at the quick budget, or its own seed count)
    budget_overrides: tuple[tuple[str, Changes], ...] = ()
    #: this entry's observation encoder ("": the suite's ``encoder``); a suite may grid over encoders
    encoder: str = ""
    #: per budget name, this entry's own seed count where it runs more seeds than the budget's protocol
    #: (a screen's confirmed rows); unlike a ``budget.n_seeds`` change it keeps the entry's job ids, so the
    #: seed-0 run of a screen counts as the first of the confirmation
    seeds: tuple[tuple[str, int], ...] = ()
    #: the budgets this entry runs at (empty: every budget of its suite); a cell too costly for a budget is
    #: left out of its grid there (the aim suite's ResNet-18 rows at ``long``)
    budgets: tuple[str, ...] = ()

    @staticmethod
    def of(method: str, archs: tuple[str, ...] | list[str], overrides: dict | None = None,
           samplers: list[dict] | None = None, budget_overrides: dict[str, Changes] | None = None,
           encoder: str = "", seeds: dict[str, int] | None = None,
           budgets: tuple[str, ...] | list[str] = ()) -> GridEntry:
        for name, n in (seeds or {}).items():
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise ValueError(f"grid entry {method}: seeds[{name!r}] must be an int of at least 1, "
                                 f"not {n!r}")
        for name, changes in (budget_overrides or {}).items():
            if not isinstance(changes, Changes):
                raise TypeError(f"grid entry {method}: budget_overrides[{name!r}] must be a "
                                "harness.specs.Changes (Changes.of(method=..., budget=..., sampler=...)), "
                                f"not {type(changes).__name__}")
        return GridEntry(method, tuple(archs), _freeze(overrides),
                         tuple(_freeze(s) for s in (samplers or [{}])),
                         tuple(sorted((budget_overrides or {}).items())), encoder,
                         tuple(sorted((seeds or {}).items())), tuple(budgets))

    def with_overrides(self, overrides: dict[str, Any]) -> GridEntry:
        """This entry with ``overrides`` as its method-config overrides, every other field kept (a suite
        derived from another's grid)."""
        return dataclasses.replace(self, overrides=_freeze(overrides))

    def runs_at(self, budget: str) -> bool:
        """Whether this entry is in its suite's grid under ``budget``."""
        return not self.budgets or budget in self.budgets

    def changes_for(self, budget: str) -> Changes:
        """What this entry changes under ``budget``."""
        return dict(self.budget_overrides).get(budget, NO_CHANGES)

    def overrides_for(self, budget: str) -> tuple[tuple[tuple[str, Any], ...], dict[str, Any]]:
        """(method-config overrides, budget-field changes) under ``budget``."""
        changes = self.changes_for(budget)
        return _freeze({**dict(self.overrides), **dict(changes.method)}), dict(changes.budget)

    def seeds_for(self, budget: str) -> int | None:
        """This entry's own seed count under ``budget`` (None: the budget's ``n_seeds``)."""
        return dict(self.seeds).get(budget)

    def samplers_for(self, budget: str) -> tuple[tuple[tuple[str, Any], ...], ...]:
        """The sampler variants under ``budget``, with its sampler changes merged in."""
        extra = dict(self.changes_for(budget).sampler)
        return tuple(_freeze({**dict(s), **extra}) for s in self.samplers) if extra else self.samplers


def per_arch(changes: dict[str, dict[str, dict[str, Any]]]) -> tuple:
    """``{budget: {arch: {field: value}}}`` frozen for :attr:`Suite.arch_budgets`."""
    return tuple(sorted((b, tuple(sorted((a, _freeze(c)) for a, c in archs.items())))
                        for b, archs in changes.items()))


@dataclass(frozen=True)
class CellRef:
    """A grid cell a claim names: a method on an architecture, with exact sampler options (None: the method's
    only cell there, or its default-sampler one)."""

    method: str
    arch: str
    sampler: tuple[tuple[str, Any], ...] | None = None
    #: the observation encoder (a suite that grids over encoders); None: any
    encoder: str | None = None


@dataclass(frozen=True)
class Compare:
    """``a`` does better than ``b`` on ``metric`` (``better``: higher or lower is better); with ``ratio``
    (lo, hi), instead: the ratio of ``a``'s mean to ``b``'s lies within [lo, hi]."""

    a: CellRef
    b: CellRef
    metric: str
    better: str = "higher"
    ratio: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.better not in ("higher", "lower"):
            raise ValueError(f"Compare {self.metric}: better must be higher or lower, not {self.better!r}")
        if self.ratio is not None and not 0 <= self.ratio[0] < self.ratio[1]:
            raise ValueError(f"Compare {self.metric}: ratio must be (lo, hi) with 0 <= lo < hi, not "
                             f"{self.ratio}")


@dataclass(frozen=True)
class AnyOf:
    """A group inside a claim's ``all_of``: at least one of these comparisons holds."""

    options: tuple[Compare, ...]


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims a suite can test, as data: every comparison of ``all_of`` must hold, and at
    least one of ``any_of`` (when given); ``harness report`` decides its verdict from the runs' statistics."""

    id: str
    sentence: str
    where: str
    all_of: tuple[Compare | AnyOf, ...] = ()
    any_of: tuple[Compare, ...] = ()


@dataclass(frozen=True)
class Suite:
    """A declarative benchmark: env, dataset, grid, budgets and the reports it feeds."""

    name: str
    env: str
    description: str
    grid: tuple[GridEntry, ...]
    budgets: tuple[Budget, ...]
    feeds: tuple[str, ...] = ()
    #: observation encoder of every method (one of its ``encoders``; auto: CNN for images, MLP for vectors)
    encoder: str = "auto"
    #: per budget name, budget-field changes for one architecture (the paper trains the kitchen's
    #: transformer at another learning rate and batch size); see :func:`per_arch`. A grid entry's own
    #: budget ``Changes`` win over these. Recorded with every run like any budget field.
    arch_budgets: tuple[tuple[str, tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]], ...] = ()
    #: the suite whose trained models this one's jobs share: a job trains as that suite's job of the same
    #: env, method, architecture, seed, budget and config would, and ``harness run`` loads that job's stored
    #: model when one is FINISHED (so a suite of sampling variants evaluates a model trained elsewhere)
    trains_with: str = ""
    #: after each evaluation, time this many calls of the policy at batch 1 (one observation of the
    #: held-out demonstrations, one action; harness.timing): metrics sampling_ms, max_hz. 0: not timed
    time_actions: int = 0
    #: the paper's claims its runs can test (``harness report`` writes claims.md with their verdicts)
    claims: tuple[Claim, ...] = ()

    def budget(self, name: str) -> Budget:
        for b in self.budgets:
            if b.name == name:
                return b
        valid = ", ".join(b.name for b in self.budgets)
        raise ValueError(f"unknown budget {name!r} for suite {self.name}; valid budgets: {valid}")

    def methods(self) -> list[str]:
        return list(dict.fromkeys(g.method for g in self.grid))

    def arch_changes(self, budget: str, arch: str) -> dict[str, Any]:
        """The budget-field changes of ``arch`` under ``budget`` (none for most)."""
        return dict(dict(dict(self.arch_budgets).get(budget, ())).get(arch, ()))

    def archs(self) -> list[str]:
        return list(dict.fromkeys(a for g in self.grid for a in g.archs))


def sampler_str(sampler: tuple[tuple[str, Any], ...]) -> str:
    return ",".join(f"{k}={json.dumps(v)}" for k, v in sampler) if sampler else "default"


def parse_sampler(text: str) -> tuple[tuple[str, Any], ...]:
    if text == "default":
        return ()
    out = []
    for part in text.split(","):
        k, _, v = part.partition("=")
        out.append((k, json.loads(v)))
    return tuple(out)


@dataclass(frozen=True)
class JobKey:
    """The fields a job id is made of, in its order (then the config hash)."""

    suite: str
    env: str
    method: str
    arch: str
    sampler: tuple[tuple[str, Any], ...]
    seed: int
    budget: str


ID_FORMAT = SEP.join([*("s<seed>" if f.name == "seed" else f.name for f in dataclasses.fields(JobKey)),
                      "hash"])


@dataclass(frozen=True)
class RunOptions:
    """Options of ``harness run`` that reach an env's evaluation (``Env.evaluate``, ``Env.eval_protocol``): an
    env records them in its metrics and protocol where they change its numbers; not part of a job's id."""

    realtime: bool = option(False, "an env that plays at a fixed rate (aim) charges each decision its "
                                   "wall-clock time instead of a latency calibrated at the start of the "
                                   "evaluation")


#: the options of a run that gives none
NO_OPTIONS = RunOptions()


@dataclass(frozen=True)
class JobSpec(JobKey):
    """One training seed of one grid cell under one budget: a single MLflow run."""

    method_config: dict[str, Any] = dataclasses.field(compare=False, hash=False, default_factory=dict)
    budget_config: dict[str, Any] = dataclasses.field(compare=False, hash=False, default_factory=dict)
    #: observation encoder (one of the method's ``encoders``) and an optional local weights file for it
    encoder: str = dataclasses.field(compare=False, default="auto")
    encoder_weights: str = dataclasses.field(compare=False, default="")
    #: what ``harness run`` passes to the env's evaluation (not part of the id)
    options: RunOptions = dataclasses.field(compare=False, default=NO_OPTIONS)

    def resolved(self) -> dict[str, Any]:
        """The fully resolved config: what the MLflow run's params record."""
        return {
            "suite": self.suite, "env": self.env, "method": self.method, "arch": self.arch,
            "sampler": dict(self.sampler), "seed": self.seed, "budget": self.budget_config,
            "method_config": self.method_config,
            "encoder": {"name": self.encoder, "weights": self.encoder_weights},
        }

    @property
    def config_hash(self) -> str:
        return stable_hash(self.resolved())

    @property
    def id(self) -> str:
        return SEP.join([*(_id_part(f.name, getattr(self, f.name)) for f in dataclasses.fields(JobKey)),
                         self.config_hash])


def _id_part(name: str, value: Any) -> str:
    if name == "sampler":
        return sampler_str(value)
    return f"s{value}" if name == "seed" else str(value)


@dataclass(frozen=True)
class ParsedJobId(JobKey):
    """A job id read back: its key fields and the hash of the config it was made with."""

    config_hash: str = ""


def parse_job_id(job_id: str) -> ParsedJobId:
    names = [f.name for f in dataclasses.fields(JobKey)]
    parts = job_id.split(SEP)
    seed_at = names.index("seed")
    if len(parts) != len(names) + 1 or not parts[seed_at].startswith("s") or not parts[seed_at][1:].isdigit():
        raise ValueError(f"not a job id: {job_id!r}; expected {ID_FORMAT}")
    values: dict[str, Any] = dict(zip(names, parts, strict=False))
    values["sampler"] = parse_sampler(values["sampler"])
    values["seed"] = int(values["seed"][1:])
    return ParsedJobId(**values, config_hash=parts[-1])



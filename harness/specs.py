"""Frozen specs: budgets, suites and jobs.

A suite is data: an environment, a grid of method x architecture x sampler options,
the budgets it can run under, and the reports it feeds. The protocol expands it into
``JobSpec``s whose ids are deterministic, readable strings that parse back.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from harness.config import option, stable_hash, to_dict

BUDGET_NAMES = ("smoke", "quick", "paper")
SEP = "__"


@dataclass(frozen=True)
class Budget:
    """The training and evaluation cost of every job of a suite, identical across methods."""

    name: str = option("quick", "budget name: smoke (CI), quick (a laptop) or paper (the paper's settings)")
    epochs: int = option(10, "passes over the training set")
    batch_size: int = option(32, "examples per optimiser step")
    lr: float = option(1e-4, "initial Adam learning rate")
    lr_schedule: str = option("cosine", "learning-rate schedule over all steps: cosine or constant")
    max_steps: int = option(0, "stop after this many optimiser steps (0: no cap)")
    max_train_examples: int = option(0, "train on a fixed-seed subset of this size (0: all demonstrations)")
    n_eval: int = option(100, "evaluation size: samples per observation (single-step envs) or rollouts")
    n_seeds: int = option(3, "training seeds of the protocol")

    def __post_init__(self) -> None:
        if self.name not in BUDGET_NAMES:
            raise ValueError(f"unknown budget {self.name!r}; valid budgets: {', '.join(BUDGET_NAMES)}")
        if self.lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"budget {self.name}: lr_schedule must be cosine or constant, not {self.lr_schedule!r}")


def _freeze(d: dict[str, Any] | tuple | None) -> tuple[tuple[str, Any], ...]:
    if d is None:
        return ()
    items = d.items() if isinstance(d, dict) else d
    return tuple(sorted((str(k), v) for k, v in items))


@dataclass(frozen=True)
class GridEntry:
    """One method of a suite, on some architectures, with config overrides and sampler variants."""

    method: str
    archs: tuple[str, ...]
    overrides: tuple[tuple[str, Any], ...] = ()
    samplers: tuple[tuple[tuple[str, Any], ...], ...] = ((),)
    #: per budget name, overrides that apply under that budget only: method-config fields, budget
    #: fields prefixed "budget." (e.g. fewer counter-examples and steps for an energy model at the
    #: quick budget, or "budget.n_seeds") and sampler options prefixed "sampler." (merged into every
    #: sampler variant, so they show in the job id and the table label). Recorded with every run;
    #: reports list them under their tables.
    budget_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()

    @staticmethod
    def of(method: str, archs: tuple[str, ...] | list[str], overrides: dict | None = None,
           samplers: list[dict] | None = None, budget_overrides: dict[str, dict] | None = None) -> GridEntry:
        return GridEntry(method, tuple(archs), _freeze(overrides),
                         tuple(_freeze(s) for s in (samplers or [{}])),
                         tuple(sorted((b, _freeze(o)) for b, o in (budget_overrides or {}).items())))

    def overrides_for(self, budget: str) -> tuple[tuple[tuple[str, Any], ...], dict[str, Any]]:
        """(method-config overrides, budget-field changes) under ``budget``."""
        extra = dict(dict(self.budget_overrides).get(budget, ()))
        changes = {k[len("budget."):]: v for k, v in extra.items() if k.startswith("budget.")}
        method = {k: v for k, v in extra.items() if not k.startswith(("budget.", "sampler."))}
        return _freeze({**dict(self.overrides), **method}), changes

    def samplers_for(self, budget: str) -> tuple[tuple[tuple[str, Any], ...], ...]:
        """The sampler variants under ``budget``, with its "sampler." overrides merged in."""
        extra = {k[len("sampler."):]: v for k, v in dict(dict(self.budget_overrides).get(budget, ())).items()
                 if k.startswith("sampler.")}
        return tuple(_freeze({**dict(s), **extra}) for s in self.samplers) if extra else self.samplers


@dataclass(frozen=True)
class Suite:
    """A declarative benchmark: env, dataset, grid, budgets and the reports it feeds."""

    name: str
    env: str
    description: str
    grid: tuple[GridEntry, ...]
    budgets: tuple[Budget, ...]
    feeds: tuple[str, ...] = ()
    #: observation encoder of every method (methods.nets.ENCODERS; auto: CNN for images, MLP for vectors)
    encoder: str = "auto"

    def budget(self, name: str) -> Budget:
        for b in self.budgets:
            if b.name == name:
                return b
        valid = ", ".join(b.name for b in self.budgets)
        raise ValueError(f"unknown budget {name!r} for suite {self.name}; valid budgets: {valid}")

    def methods(self) -> list[str]:
        return list(dict.fromkeys(g.method for g in self.grid))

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
class JobSpec:
    """One training seed of one grid cell under one budget: a single MLflow run."""

    suite: str
    env: str
    method: str
    arch: str
    sampler: tuple[tuple[str, Any], ...]
    seed: int
    budget: str
    method_config: dict[str, Any] = dataclasses.field(compare=False, hash=False, default_factory=dict)
    budget_config: dict[str, Any] = dataclasses.field(compare=False, hash=False, default_factory=dict)
    #: observation encoder (methods.nets.ENCODERS) and an optional local weights file for it
    encoder: str = dataclasses.field(compare=False, default="auto")
    encoder_weights: str = dataclasses.field(compare=False, default="")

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
        parts = [self.suite, self.env, self.method, self.arch, sampler_str(self.sampler),
                 f"s{self.seed}", self.budget, self.config_hash]
        return SEP.join(parts)

    @property
    def cell(self) -> tuple[str, str, str]:
        """The grid cell this job belongs to (what a report row aggregates over seeds)."""
        return (self.method, self.arch, sampler_str(self.sampler))


@dataclass(frozen=True)
class ParsedJobId:
    suite: str
    env: str
    method: str
    arch: str
    sampler: tuple[tuple[str, Any], ...]
    seed: int
    budget: str
    config_hash: str


def parse_job_id(job_id: str) -> ParsedJobId:
    parts = job_id.split(SEP)
    if len(parts) != 8 or not parts[5].startswith("s") or not parts[5][1:].isdigit():
        raise ValueError(
            f"not a job id: {job_id!r}; expected "
            "suite__env__method__arch__sampler__s<seed>__budget__hash"
        )
    suite, env, method, arch, sampler, seed, budget, h = parts
    return ParsedJobId(suite, env, method, arch, parse_sampler(sampler), int(seed[1:]), budget, h)


def budget_dict(b: Budget) -> dict[str, Any]:
    return to_dict(b)

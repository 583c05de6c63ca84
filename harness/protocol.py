"""Expand a suite into frozen job specs (grid x seeds under one budget)."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from harness.config import replace_checked, to_dict
from harness.registry import ENVS, METHODS, SUITES
from harness.specs import JobSpec, Suite, budget_dict, parse_job_id


class ProtocolError(ValueError):
    """A bad selection (method, architecture, seeds) for a suite."""


def _check_subset(kind: str, chosen: Iterable[str], valid: Sequence[str], suite: str) -> None:
    for name in chosen:
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ProtocolError(f"unknown {kind} {name!r} for suite {suite}{hint}; "
                                f"valid {kind}s: {', '.join(valid)}")


def resolve_method_config(method: str, overrides: tuple[tuple[str, Any], ...], where: str) -> dict[str, Any]:
    cls = METHODS.get(method)
    cfg = replace_checked(cls.Config(), dict(overrides), where)
    return to_dict(cfg)


def expand(suite: Suite, budget: str, methods: Sequence[str] | None = None,
           archs: Sequence[str] | None = None, seeds: int | None = None,
           encoder_weights: str = "") -> list[JobSpec]:
    """Every job of ``suite`` under ``budget``, optionally restricted to some methods/archs."""
    b = suite.budget(budget)
    ENVS.get(suite.env)  # fail early on an unknown env
    if methods:
        _check_subset("method", methods, suite.methods(), suite.name)
    if archs:
        _check_subset("architecture", archs, suite.archs(), suite.name)
    n_seeds = b.n_seeds if seeds is None else seeds
    if encoder_weights and suite.encoder != "resnet18":
        raise ProtocolError(f"--encoder-weights loads a ResNet-18 encoder; suite {suite.name} uses the "
                            f"{suite.encoder} encoder")
    if encoder_weights and not Path(encoder_weights).is_file():
        raise ProtocolError(f"--encoder-weights: no such file {encoder_weights}")
    if n_seeds < 1:
        raise ProtocolError(f"--seeds must be at least 1, not {n_seeds}")
    jobs: list[JobSpec] = []
    for entry in suite.grid:
        if methods and entry.method not in methods:
            continue
        where = f"suite {suite.name}, method {entry.method}"
        overrides, changes = entry.overrides_for(b.name)
        cfg = resolve_method_config(entry.method, overrides, where)
        entry_budget = budget_dict(replace_checked(b, changes, where + ", budget " + b.name))
        for arch in entry.archs:
            if archs and arch not in archs:
                continue
            for sampler in entry.samplers_for(b.name):
                replace_checked(METHODS.get(entry.method).Sampler(), dict(sampler), where + ", sampler options")
                # a "budget.n_seeds" override sets an entry's own seed count unless --seeds is given
                for seed in range(entry_budget["n_seeds"] if seeds is None else seeds):
                    jobs.append(JobSpec(suite.name, suite.env, entry.method, arch, sampler, seed, b.name,
                                        method_config=cfg, budget_config=entry_budget,
                                        encoder=suite.encoder, encoder_weights=encoder_weights))
    ids = [j.id for j in jobs]
    if len(set(ids)) != len(ids):
        raise ProtocolError(f"suite {suite.name}: the grid repeats a job")
    return jobs


def job_from_id(job_id: str) -> JobSpec:
    """The job spec a job id names, rebuilt from the registries; fails if its config changed."""
    p = parse_job_id(job_id)
    suite = SUITES.get(p.suite)
    for job in expand(suite, p.budget, methods=[p.method], archs=[p.arch], seeds=p.seed + 1):
        if job.id == job_id:
            return job
    raise ProtocolError(f"job id {job_id!r} no longer matches suite {p.suite}: its resolved config "
                        f"(hash {p.config_hash}) changed or the cell left the grid")

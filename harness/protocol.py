"""Expand a suite into frozen job specs (grid x seeds under one budget).

Expansion checks the whole grid before any job exists: the env, every method and its
architectures, the encoder, method-config, budget and sampler fields, and the tables the suite
feeds. A typo fails here in one line naming the valid choices, never inside a worker.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from harness.config import replace_checked, to_dict
from harness.overrides import Override, changes_for, check_overrides
from harness.registry import ENVS, METHODS, REPORTS, SUITES, RegistryError, did_you_mean
from harness.specs import NO_OPTIONS, PRECISIONS, Budget, GridEntry, JobSpec, RunOptions, Suite, parse_job_id


class ProtocolError(ValueError):
    """A bad suite or selection (method, architecture, seeds) for a suite."""


def _unknown(kind: str, name: str, valid: Sequence[str], where: str) -> ProtocolError:
    return ProtocolError(did_you_mean(kind, name, valid, where))


def _check_subset(kind: str, chosen: Iterable[str], valid: Sequence[str], suite: str) -> None:
    for name in chosen:
        if name not in valid:
            raise _unknown(kind, name, valid, f"suite {suite}")


def resolve_method_config(method: str, overrides: tuple[tuple[str, Any], ...], where: str) -> dict[str, Any]:
    cfg = replace_checked(METHODS.get(method).Config(), dict(overrides), where)
    return to_dict(cfg)


def sampler_options(method: str, sampler: tuple[tuple[str, Any], ...], where: str) -> dict[str, Any]:
    """A job's sampler options with the method's defaults filled in (checks the field names)."""
    return to_dict(replace_checked(METHODS.get(method).Sampler(), dict(sampler), where + ", sampler options"))


def check_suite(suite: Suite) -> None:
    """Everything a suite names exists: env, methods, architectures, encoder, reports."""
    try:
        ENVS.get(suite.env)
        for feed in suite.feeds:
            REPORTS.get(feed)
        classes = {entry.method: METHODS.get(entry.method) for entry in suite.grid}
    except RegistryError as e:
        raise ProtocolError(f"suite {suite.name}: {e.args[0]}") from None
    for entry in suite.grid:
        cls = classes[entry.method]
        where = f"suite {suite.name}, method {entry.method}"
        for arch in entry.archs:
            if arch not in cls.archs:
                raise _unknown("architecture", arch, cls.archs, where)
        names = [b.name for b in suite.budgets]
        for budget, _ in entry.seeds:
            if budget not in names:
                raise _unknown("budget", budget, names, where + ", seeds")
        for budget in entry.budgets:
            if budget not in names:
                raise _unknown("budget", budget, names, where + ", budgets")
        encoder = entry.encoder or suite.encoder
        if encoder not in cls.encoders:
            raise _unknown("encoder", encoder, cls.encoders, where)
    if suite.trains_with:
        other = SUITES.get(suite.trains_with) if suite.trains_with in SUITES else None
        if other is None or other.trains_with or other.env != suite.env:
            raise ProtocolError(f"suite {suite.name}: trains_with {suite.trains_with!r} must name a "
                                f"suite of the same env ({suite.env}) that trains its own models; suites: "
                                f"{', '.join(n for n in SUITES.names() if not SUITES.get(n).trains_with)}")
    known = sorted({a for cls in classes.values() for a in cls.archs})
    for budget, per in suite.arch_budgets:
        suite.budget(budget)
        for arch, _ in per:
            if arch not in known:
                raise _unknown("architecture", arch, known, f"suite {suite.name}, arch_budgets[{budget}]")


def _entry_jobs(suite: Suite, entry: GridEntry, b: Budget, archs: Sequence[str] | None, seeds: int | None,
                encoder_weights: str, precision: str | None = None, sets: Sequence[Override] = (),
                options: RunOptions = NO_OPTIONS) -> list[JobSpec]:
    """The jobs of one grid entry under budget ``b`` (every field checked); ``precision``, when given, is
    every job's training precision (``harness run --precision``: it wins over the budget's); ``sets``
    (``harness run --set``) win over the entry's own method and budget overrides."""
    where = f"suite {suite.name}, method {entry.method}"
    overrides, changes = entry.overrides_for(b.name)
    overrides = tuple({**dict(overrides),
                       **changes_for(sets, "method", METHODS.get(entry.method).Config)}.items())
    changes = {**changes, **changes_for(sets, "budget", Budget)}
    cfg = resolve_method_config(entry.method, overrides, where)
    samplers = entry.samplers_for(b.name)
    for sampler in samplers:
        sampler_options(entry.method, sampler, where)
    jobs = []
    for arch in entry.archs:
        # the entry's own budget overrides win over its architecture's, and a chosen precision over both
        budget = to_dict(replace_checked(b, {**suite.arch_changes(b.name, arch), **changes,
                                             **({"precision": precision} if precision else {})},
                                         f"{where}, architecture {arch}, budget {b.name}"))
        if archs and arch not in archs:
            continue
        # --seeds wins over the entry's own seed count, which wins over the budget's (its n_seeds, which a
        # "budget.n_seeds" change sets, as part of the job ids)
        n_seeds = seeds if seeds is not None else entry.seeds_for(b.name) or budget["n_seeds"]
        encoder = entry.encoder or suite.encoder
        # a weights file goes to the encoders that load one (another entry's CNN keeps its job id)
        weights = encoder_weights if encoder in METHODS.get(entry.method).pretrained_encoders else ""
        jobs += [JobSpec(suite.name, suite.env, entry.method, arch, sampler, seed, b.name, method_config=cfg,
                         budget_config=budget, encoder=encoder, encoder_weights=weights, options=options)
                 for sampler in samplers for seed in range(n_seeds)]
    return jobs


def expand(suite: Suite, budget: str, methods: Sequence[str] | None = None,
           archs: Sequence[str] | None = None, seeds: int | None = None,
           encoder_weights: str = "", precision: str | None = None,
           sets: Sequence[Override] = (), options: RunOptions = NO_OPTIONS) -> list[JobSpec]:
    """Every job of ``suite`` under ``budget``, optionally restricted to some methods/archs; ``precision``
    (float32 or bfloat16; None: the budget's) is every job's training precision, so part of its id; ``sets``
    (``harness run --set``) change method and budget fields of every job they apply to."""
    b = suite.budget(budget)  # an unknown budget names the valid ones
    check_suite(suite)
    if methods:
        _check_subset("method", methods, suite.methods(), suite.name)
    if archs:
        _check_subset("architecture", archs, suite.archs(), suite.name)
    if seeds is not None and seeds < 1:
        raise ProtocolError(f"--seeds must be at least 1, not {seeds} (leave it out for the budget's own "
                            "seed count)")
    if precision is not None and precision not in PRECISIONS:
        raise ProtocolError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if encoder_weights:
        _check_encoder_weights(suite, encoder_weights)
    grid = [e for e in suite.grid if e.runs_at(b.name)]
    for m in methods or ():
        if not any(e.method == m for e in grid):  # of the suite, but none of its cells at this budget
            at = sorted({n for e in suite.grid if e.method == m for n in e.budgets})
            raise ProtocolError(f"suite {suite.name}: method {m!r} has no cell at budget {budget} "
                                f"(it runs at {', '.join(at)}); methods at {budget}: "
                                f"{', '.join(dict.fromkeys(e.method for e in grid))}")
    chosen = [e for e in grid if not methods or e.method in methods]
    check_overrides(sets, [METHODS.get(e.method).Config for e in chosen], Budget)
    # every entry is resolved (so checked), then the selection applies
    jobs = [job for entry in grid
            for job in _entry_jobs(suite, entry, b, archs, seeds, encoder_weights, precision, sets, options)
            if not methods or entry.method in methods]
    ids = [j.id for j in jobs]
    if len(set(ids)) != len(ids):
        raise ProtocolError(f"suite {suite.name}: the grid repeats a job")
    return jobs


def _check_encoder_weights(suite: Suite, path: str) -> None:
    """Some entry's encoder loads weights (those that do not are given none)."""
    loads = [e for e in suite.grid
             if (e.encoder or suite.encoder) in METHODS.get(e.method).pretrained_encoders]
    if not loads:
        used = sorted({e.encoder or suite.encoder for e in suite.grid})
        pretrained = sorted({p for e in suite.grid for p in METHODS.get(e.method).pretrained_encoders})
        raise ProtocolError(f"--encoder-weights: suite {suite.name} uses the {', '.join(used)} "
                            "encoder, which loads no weights; encoders that do: "
                            f"{', '.join(pretrained) or 'none'}")
    if not Path(path).is_file():
        raise ProtocolError(f"--encoder-weights: no such file {path}")


def job_from_id(job_id: str) -> JobSpec:
    """The job spec a job id names, rebuilt from the registries; fails if its config changed."""
    p = parse_job_id(job_id)
    suite = SUITES.get(p.suite)
    for precision in (None, *PRECISIONS):  # the budget's, or one ``harness run --precision`` chose
        for job in expand(suite, p.budget, methods=[p.method], archs=[p.arch], seeds=p.seed + 1,
                          precision=precision):
            if job.id == job_id:
                return job
    raise ProtocolError(f"job id {job_id!r} no longer matches suite {p.suite}: its resolved config "
                        f"(hash {p.config_hash}) changed or the cell left the grid")

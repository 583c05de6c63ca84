"""The ``harness`` command: list, run, plan, report, data, export, import, rescore.

Each subcommand's options are a frozen config dataclass; its field help texts are
the ``--help``. Bad input exits with status 2 and one line, before any training.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.config import option


@dataclass(frozen=True)
class StoreOptions:
    """The tracking store, an option of every subcommand that reads or writes runs."""

    tracking_uri: str = option("", "MLflow tracking URI (default: $MLFLOW_TRACKING_URI or "
                                   "sqlite:///results/mlflow.db)")


@dataclass(frozen=True)
class ListArgs:
    """List what is registered: methods, envs, suites, reports or data builders (all when omitted)."""

    what: str = option("", "methods, envs, suites, reports or data")


@dataclass(frozen=True)
class RunArgs(StoreOptions):
    """Train and evaluate a suite's grid, logging one MLflow run per job."""

    suite: str = option("", "suite to run (see `harness list suites`)")
    budget: str = option("quick", "training budget: smoke, quick, long (where the suite has it) or "
                                         "paper")
    methods: str = option("", "comma-separated subset of the suite's methods (default: all)")
    archs: str = option("", "comma-separated subset of the suite's architectures (default: all)")
    seeds: int | None = option(None,
                               "number of training seeds, at least 1 (default: the budget's protocol, 3)")
    seed_ids: str = option("", "comma-separated training seeds to run, of the grid's (0 to --seeds - 1): "
                               "e.g. 2, or 1,2 (default: all of them)")
    workers: int | None = option(None, "worker processes of the local executor, at least 1 (default: "
                                       "the number of CPU cores)")
    executor: str = option("local", "where tasks run: local (a pool of --workers processes) or ray (a Ray "
                                    "cluster: --address, else a local one with this machine's cores)")
    address: str = option("", "with --executor ray: the address of a running Ray cluster (e.g. "
                              "ray://head:10001 or auto)")
    cpus_per_task: int = option(1, "with --executor ray: CPUs each training task asks Ray for (its torch "
                                   "threads)")
    rerun: bool = option(False, "run every job again, even those with a FINISHED run")
    rerun_before: str = option("", "run again every job without a FINISHED run started at this time or later "
                                   "(ISO 8601, e.g. 2026-12-18T02:45; UTC unless it gives an offset): a "
                                   "--rerun that, stopped part way and started again with the same time, "
                                   "goes on where it stopped (resume files and sealed evaluations written "
                                   "since are kept)")
    allow_other_data: bool = option(False, "train even where the suite's finished runs of the same env "
                                           "and budget used other demonstrations (another dataset "
                                           "fingerprint); `harness report` then needs --allow-mixed "
                                           "dataset_fingerprint to show them")
    reuse_models: bool = option(False, "with --rerun or --rerun-before: a job whose training a FINISHED "
                                       "run stored (model.pt) is evaluated again with that model, not "
                                       "trained again (e.g. to score it by a new protocol)")
    encoder_weights: str = option("", "local file of weights for the suite's pixel encoder (e.g. ResNet-18); "
                                      "nothing is downloaded")
    device: str = option("auto", "where models train and sample: cpu, cuda, or auto (cuda when PyTorch "
                                 "sees one, else cpu); recorded with every run, not part of its id")
    precision: str = option("", "training precision: float32, bfloat16 (autocast around the forward pass and "
                                "loss), or auto (bfloat16 where the device computes it natively: a "
                                "CUDA device with bfloat16, a CPU with AMX-BF16 or AVX512-BF16; else "
                                "float32); default: the budget's, float32. Part of each job's config and id")
    allow_slow_precision: bool = option(False, "train in bfloat16 even where the device only emulates "
                                               "it (a CPU without AMX-BF16 or AVX512-BF16: a step 5-22x as "
                                               "long as in float32, measured)")
    set: tuple[str, ...] = option((), "SCOPE.FIELD=VALUE, repeatable: change a method-config field of "
                                      "every job whose method has it (method.n_timesteps=20) or a budget "
                                      "field of every job (budget.lr=1e-4); typed and checked like the "
                                      "field, part of each job's config and id")
    dry_run: bool = option(False, "expand the grid and print each job id; train nothing, touch no store")
    json: bool = option(False, "with --dry-run: one JSON object per job with its fully resolved config")
    realtime: bool = option(False, "envs that play at a fixed rate (aim) charge each decision its "
                                   "wall-clock time instead of the latency calibrated at the start (recorded "
                                   "as the metric realtime; add --rerun to replace calibrated runs)")


@dataclass(frozen=True)
class ReportArgs(StoreOptions):
    """Rebuild every table and figure from the logged runs (never trains)."""

    suite: str = option("", "only this suite (default: every suite with runs)")
    out: str = option("reports", "output directory")
    allow_mixed: str = option("", "comma-separated evaluation-manifest fields (dataset_fingerprint, device, "
                                  "version.torch, ...) on which a table's runs may differ; said under "
                                  "each table")
    from_: str = option("", "build from this run export (`harness export`, e.g. results/reference) "
                            "instead of a tracking store: its runs are read into a temporary store; nothing "
                            "else is read")


@dataclass(frozen=True)
class PlanArgs:
    """Measure what a suite's grid will cost on this machine (a few training steps and rollouts of each
    cell, on one thread) and print the plan: each cell's core-hours and the wall time on the cores."""

    suite: str = option("", "suite to plan (see `harness list suites`)")
    budget: str = option("quick", "training budget: smoke, quick, long (where the suite has it) or "
                                         "paper")
    methods: str = option("", "comma-separated subset of the suite's methods (default: all)")
    archs: str = option("", "comma-separated subset of the suite's architectures (default: all)")
    seeds: int | None = option(None, "number of training seeds (default: the budget's protocol)")
    steps: int = option(20, "optimiser steps timed per cell, beyond a few warm-up ones")
    rollouts: int = option(2, "evaluation rollouts timed per cell, beyond one")
    workers: int | None = option(None, "cores the grid will run on, for the wall time (default: this "
                                       "machine's)")
    out: str = option("", "also write the plan (Markdown) to this file")
    set: tuple[str, ...] = option((), "SCOPE.FIELD=VALUE, repeatable: as `harness run --set`")


@dataclass(frozen=True)
class ExportArgs(StoreOptions):
    """Write finished runs (params, tags, metric histories, small artifacts) to a folder that can be
    committed or copied, and read back with `harness import` or `harness report --from`."""

    to: str = option("", "the export folder (replaced as a whole when the export is complete)")
    suite: str = option("", "only this suite's runs (default: every suite)")
    budget: str = option("", "only runs of this budget (default: every budget)")
    max_artifact_kb: int = option(512, "leave out artifacts larger than this many KiB (checkpoints, raw "
                                       "rollout states); each is listed in runs.jsonl")
    update: bool = option(False, "replace only --suite's runs (of --budget, if given) in the export at --to, "
                                 "keeping every other run, its artifacts and dataset facts as they are")
    resume: bool = option(False, "also carry the resume files of --suite's trainings that stopped part way "
                                 "(results/staging/_resume): `harness import` puts them back, and the same "
                                 "`harness run` goes on from them in another sitting or on another machine")


@dataclass(frozen=True)
class ImportArgs(StoreOptions):
    """Recreate the runs of an export in a tracking store: `harness report` shows them and `harness run`
    counts their jobs as done (a grid continues in another store or another sitting)."""

    src: str = option("", "the export folder (`harness export --to`)")


@dataclass(frozen=True)
class RescoreArgs(StoreOptions):
    """Compute a metric again from what finished runs stored (the kitchen's exact state Wasserstein, from
    their rollouts) and log it to the same runs; runs already exact are skipped."""

    suite: str = option("", "the suite whose runs to rescore")
    budget: str = option("", "only runs of this budget (default: every budget)")
    force: bool = option(False, "rescore runs that are already exact too")
    workers: int = option(1, "runs rescored at once, each in its own process (the CPU's threads split "
                             "between them)")


@dataclass(frozen=True)
class DataArgs:
    """Build, verify or import an env's demonstration dataset and print its summary.

    `harness data NAME --help` lists NAME's own options (from its data builder's config).
    """

    json: bool = option(False, "print the summary as one JSON object (no progress bars)")


DATA_NAME_HELP = "a data builder (`harness list data`) or an env id that declares one"


class CLIError(Exception):
    """Bad input: printed as one line, exit status 2."""


def _add_options(p: argparse.ArgumentParser, cls: type, positional: Sequence[str] = ()) -> None:
    for f in dataclasses.fields(cls):
        help_ = f.metadata.get("help", "")
        if f.name in positional:
            p.add_argument(f.name, nargs="?", default=f.default, help=help_)
            continue
        flag = "--" + f.name.strip("_").replace("_", "-")
        if f.type in (bool, "bool"):
            p.add_argument(flag, dest=f.name, action="store_true", default=f.default, help=help_)
        elif f.type == "tuple[str, ...]":  # a repeatable flag
            p.add_argument(flag, dest=f.name, action="append", default=[], metavar=f.name.upper(), help=help_)
        else:
            typ = {int: int, "int": int, "int | None": int, float: float, "float": float}.get(f.type, str)
            p.add_argument(flag, dest=f.name, type=typ, default=f.default, metavar=f.name.strip("_").upper(),
                           help=help_
                           + (f" (default: {f.default})" if f.default not in ("", 0, None) else ""))


def _parse(cls: type, ns: argparse.Namespace) -> Any:
    return cls(**{f.name: tuple(v) if isinstance(v, list) else v
                  for f in dataclasses.fields(cls) for v in [getattr(ns, f.name)]})


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="harness", description="Behaviour-cloning benchmark harness: "
                                "train, evaluate and report the methods of 'Imitating Human Behaviour "
                                "with Diffusion Models' and your own.")
    from harness import __version__

    p.add_argument("--version", action="version", version=f"harness (bc-harness) {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name, cls, pos in (("list", ListArgs, ("what",)), ("run", RunArgs, ()), ("plan", PlanArgs, ()),
                           ("report", ReportArgs, ()),
                           ("data", DataArgs, ()), ("export", ExportArgs, ()),
                           ("import", ImportArgs, ("src",)), ("rescore", RescoreArgs, ())):
        sp = sub.add_parser(name, help=cls.__doc__.splitlines()[0], description=cls.__doc__)
        _add_options(sp, cls, pos)
    return p


def _time_ms(text: str, flag: str) -> int:
    """An ISO 8601 time (UTC unless it gives an offset) in ms since the epoch."""
    import datetime

    try:
        t = datetime.datetime.fromisoformat(text)
    except ValueError:
        raise CLIError(f"{flag}: {text!r} is not an ISO 8601 time (e.g. 2026-12-18T02:45 or "
                       "2026-12-18T02:45:00+01:00)") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=datetime.UTC)
    if t > datetime.datetime.now(datetime.UTC):  # every run and file would stay older than it: never done
        raise CLIError(f"{flag}: {text!r} is in the future (UTC now: "
                       f"{datetime.datetime.now(datetime.UTC):%Y-%m-%dT%H:%M})")
    return int(t.timestamp() * 1000)


def _only_seeds(jobs: list, text: str) -> list:
    """The jobs of the seeds ``--seed-ids`` names; an id that is not a seed of the grid is an error naming
    them."""
    have = sorted({job.seed for job in jobs})
    wanted = []
    for part in _csv(text):
        if not part.isdigit() or int(part) not in have:
            raise CLIError(f"--seed-ids: {part!r} is not a seed of this grid; its seeds: "
                           f"{', '.join(map(str, have))} (--seeds sets how many)")
        wanted.append(int(part))
    return [job for job in jobs if job.seed in wanted]


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _registries() -> dict[str, Any]:
    from harness.registry import ENVS, METHODS, REPORTS, SUITES

    return {"methods": METHODS, "envs": ENVS, "suites": SUITES, "reports": REPORTS}


def _doc_line(obj: Any) -> str:
    doc = getattr(obj, "description", None)
    if isinstance(doc, str) and doc:
        return doc
    first = (getattr(obj, "__doc__", None) or "").strip().split("\n\n")[0]
    return " ".join(line.strip() for line in first.splitlines())


def cmd_list(args: ListArgs) -> int:
    regs = _registries()
    kinds = [*regs, "data"]
    if args.what and args.what not in kinds:
        raise CLIError(f"cannot list {args.what!r}; valid choices: {', '.join(kinds)}")
    for kind in kinds:
        if args.what and kind != args.what:
            continue
        if not args.what:
            print(f"{kind}:")
        entries = data_builders().items() if kind == "data" else regs[kind].items()
        for name, obj in entries:
            print(f"{'  ' if not args.what else ''}{name:<22} {_doc_line(obj)}")
    return 0


def cmd_run(args: RunArgs) -> int:
    from harness.overrides import parse_overrides
    from harness.protocol import expand
    from harness.registry import SUITES
    from harness.specs import RunOptions

    rerun_before = _check_run_flags(args)
    suite = SUITES.get(args.suite)
    precision = _precision(args.precision, args.device)
    sets = parse_overrides(args.set)
    jobs = expand(suite, args.budget, methods=_csv(args.methods) or None, archs=_csv(args.archs) or None,
                  seeds=args.seeds, encoder_weights=args.encoder_weights, precision=precision, sets=sets,
                  options=RunOptions(realtime=args.realtime))
    if args.seed_ids:
        jobs = _only_seeds(jobs, args.seed_ids)
    if args.dry_run:
        return _dry_run(jobs, as_json=args.json)
    from harness.backends import ExecutorError
    from harness.executor import ExecutorOptions, run_grid
    from harness.precision import slow_precision
    from harness.tracking import Tracker

    device = _device(args.device)
    precisions = {job.budget_config["precision"] for job in jobs}
    slow = slow_precision(precisions, device)
    if slow and not args.allow_slow_precision:
        raise CLIError(f"{slow}; train in float32 (--precision float32, every budget's), or pass "
                       "--allow-slow-precision to train in bfloat16 anyway")
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    _prepare_envs(sorted({job.env for job in jobs}))
    if not args.allow_other_data:
        _check_datasets(suite.name, jobs, tracker, args.rerun, rerun_before)
    chosen = f" (--precision {args.precision})" if args.precision == "auto" else ""
    print(f"suite {suite.name}, budget {args.budget}: {len(jobs)} job{'' if len(jobs) == 1 else 's'} on "
          f"{device}, in {', '.join(sorted(precisions))}{chosen}; tracking {tracker.uri}")
    options = ExecutorOptions(args.executor, args.address or None, args.cpus_per_task)
    try:
        summary = run_grid(jobs, tracker, workers=args.workers, rerun=args.rerun, device=device,
                           siblings=_siblings(suite, args, precision, sets), options=options,
                           reuse_models=args.reuse_models, rerun_before=rerun_before)
    except ExecutorError as e:
        raise CLIError(f"--executor {args.executor}: {e}") from None
    print(f"{summary.finished} finished, {summary.failed} failed, {summary.skipped} skipped")
    return min(summary.failed, 100)


def _check_run_flags(args: RunArgs) -> int | None:
    """The flags of ``harness run`` that only go together (one line naming them where they do not); the
    ``--rerun-before`` time in ms, if given."""
    from harness.executor import EXECUTORS
    from harness.registry import SUITES

    if not args.suite:
        raise CLIError(f"--suite is required; valid suites: {', '.join(SUITES.names())}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be at least 1, not {args.workers} (leave it out for one worker "
                       "per CPU core)")
    if args.executor not in EXECUTORS:
        raise CLIError(f"--executor: unknown executor {args.executor!r}; valid executors: "
                       f"{', '.join(EXECUTORS)}")
    if args.executor != "ray" and (args.address or args.cpus_per_task != 1):
        raise CLIError("--address and --cpus-per-task go with --executor ray")
    if args.executor == "ray" and args.workers is not None:
        raise CLIError("--workers goes with the local executor; Ray runs as many tasks at once as the "
                       "cluster's CPUs allow (--cpus-per-task each)")
    if args.cpus_per_task < 1:
        raise CLIError(f"--cpus-per-task must be at least 1, not {args.cpus_per_task}")
    if args.json and not args.dry_run:
        raise CLIError("--json goes with --dry-run (a run logs its results to the tracking store)")
    if args.rerun and args.rerun_before:
        raise CLIError("--rerun and --rerun-before: give one (--rerun runs everything again from scratch, "
                       "--rerun-before what has no FINISHED run since that time)")
    rerun_before = _time_ms(args.rerun_before, "--rerun-before") if args.rerun_before else None
    if args.reuse_models and not (args.rerun or args.rerun_before):
        raise CLIError("--reuse-models goes with --rerun or --rerun-before (without them, a job with a "
                       "FINISHED run is skipped and one without loads a stored model of its training anyway)")
    return rerun_before


def _siblings(suite: Any, args: RunArgs, precision: str | None, sets: Sequence[Any]) -> list[Any]:
    """The jobs whose stored models this grid may load: its own suite's whole grid, and the suite it trains
    with."""
    from harness.overrides import applying_to
    from harness.protocol import expand
    from harness.registry import METHODS, SUITES

    siblings = expand(suite, args.budget, archs=_csv(args.archs) or None, seeds=args.seeds,
                      encoder_weights=args.encoder_weights, precision=precision, sets=sets)
    if suite.trains_with:
        other = SUITES.get(suite.trains_with)
        archs = [a for a in (_csv(args.archs) or suite.archs()) if a in other.archs()]
        siblings += expand(other, args.budget, archs=archs or None, seeds=args.seeds,
                           encoder_weights=args.encoder_weights, precision=precision,
                           sets=applying_to(sets, [METHODS.get(m).Config for m in other.methods()]))
    return siblings


def _device(device: str) -> str:
    """``--device`` resolved (``auto``: cuda where PyTorch sees one), or a CLIError."""
    from harness.device import resolve_device

    try:
        return resolve_device(device)
    except ValueError as e:
        raise CLIError(f"--device: {e}") from None


def _precision(choice: str, device: str) -> str | None:
    """``--precision`` resolved on ``--device`` (``auto``: bfloat16 where it computes it natively, else
    float32); None: each budget's own."""
    from harness.precision import resolve_precision

    if not choice:
        return None
    # the device is resolved only for auto: a dry run of float32 or bfloat16 jobs needs no device
    return resolve_precision(choice, _device(device) if choice == "auto" else "cpu")


def _dry_run(jobs: list[Any], as_json: bool) -> int:
    """Each job id (or its resolved config as JSON), then how many trainings the grid holds."""
    import json

    from harness.job import train_key, trainer_name
    from harness.protocol import sampler_options
    from harness.registry import ENVS

    envs = {name: ENVS.get(name)().describe() for name in sorted({j.env for j in jobs})}
    for job in jobs:
        if not as_json:
            print(job.id)
            continue
        print(json.dumps({"job_id": job.id, **job.resolved(),
                          "sampler_options": sampler_options(job.method, job.sampler, job.id),
                          "trains_as": trainer_name(job), "env_config": envs[job.env]}))
    if not as_json:
        trainings = len({train_key(j) for j in jobs})
        precisions = ", ".join(sorted({j.budget_config["precision"] for j in jobs}))
        print(f"{len(jobs)} jobs, {trainings} trainings in {precisions} (dry run: nothing trained, "
              "nothing logged)")
    return 0


def cmd_plan(args: PlanArgs) -> int:
    from harness.device import available_cores, cpu_model
    from harness.overrides import parse_overrides
    from harness.plan import check_sizes, measure, table
    from harness.protocol import expand
    from harness.registry import SUITES

    if not args.suite:
        raise CLIError(f"--suite is required; valid suites: {', '.join(SUITES.names())}")
    check_sizes(args.steps, args.rollouts)  # before the envs prepare their data
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be at least 1, not {args.workers}")
    out = Path(args.out) if args.out else None
    if out is not None and not out.parent.is_dir():
        raise CLIError(f"--out: no such directory: {out.parent}")
    suite = SUITES.get(args.suite)
    jobs = expand(suite, args.budget, methods=_csv(args.methods) or None, archs=_csv(args.archs) or None,
                  seeds=args.seeds, sets=parse_overrides(args.set))
    _prepare_envs(sorted({job.env for job in jobs}))
    cpu = cpu_model()
    print(f"suite {suite.name}, budget {args.budget}: {len(jobs)} jobs; timing each cell on one thread of "
          f"{cpu}", file=sys.stderr)
    costs = measure(jobs, steps=args.steps, rollouts=args.rollouts,
                    report=lambda c: print(f"  {c.method} {c.arch} {c.sampler}: {c.step_s * 1e3:.1f} ms per "
                                           f"step, {c.rollout_s:.3g} s per rollout", file=sys.stderr))
    text = (f"Plan for suite `{suite.name}`, budget `{args.budget}`, measured on {cpu} "
            f"(one thread per job, float32 unless the budget says otherwise):\n\n"
            + table(costs, args.workers or available_cores()))
    print(text)
    if out is not None:
        out.write_text(text + "\n")
    return 0


def _prepare_envs(names: list[str]) -> None:
    """Let each env build what its jobs share (the kitchen's demonstrations) once, in this process."""
    from harness.registry import ENVS

    for name in names:
        ENVS.get(name)().prepare()


def _check_datasets(suite: str, jobs: list[Any], tracker: Any, rerun: bool, rerun_before: int | None) -> None:
    """Refuse, before any training, to add runs to ``suite`` whose finished runs of the same env and budget
    were trained on other demonstrations than this machine has (another fingerprint: a dataset built again
    elsewhere, e.g. on another CPU): their tables would mix datasets, which ``harness report`` refuses. The
    runs compared are those this grid keeps, not those it runs again."""
    from harness.device import cpu_model
    from harness.job import budget_subset, env_and_data
    from harness.specs import budget_of

    done = set() if rerun else set(tracker.finished_runs(suite, since_ms=rerun_before))
    to_run = {job.id: job for job in jobs if job.id not in done}
    if not to_run:
        return
    kept = [r for r in tracker.runs(suite)
            if r.tags.get("job_id") not in to_run and r.tags.get("dataset_fingerprint")]
    for job in {(job.env, job.budget): job for job in to_run.values()}.values():
        theirs = [r for r in kept if r.tags.get("env") == job.env and r.tags.get("budget") == job.budget]
        if not theirs:
            continue
        here = budget_subset(env_and_data(job.env)[1], budget_of(job.budget_config)).fingerprint
        other = [r for r in theirs if r.tags["dataset_fingerprint"] != here]
        if not other:
            continue
        prints = sorted({r.tags["dataset_fingerprint"] for r in other})
        cpus = sorted({r.tags["cpu_model"] for r in other if r.tags.get("cpu_model")})
        where = f"on {'; '.join(cpus)}; " if cpus else ""
        raise CLIError(
            f"{job.env}, budget {job.budget}: the demonstrations here have fingerprint {here}, but "
            f"{len(other)} finished run{'' if len(other) == 1 else 's'} of suite {suite} in {tracker.uri} "
            f"trained on {', '.join(prints)} ({where}this CPU: {cpu_model()}); new runs could not share "
            "their tables (`harness report` refuses mixed dataset fingerprints). Use the demonstrations "
            "those runs used (the dataset built by `harness data` on their kind of CPU), run the suite's "
            "whole grid again (--rerun), or pass --allow-other-data")


def data_builders() -> dict[str, Any]:
    """Every data builder an env declares, by its name."""
    from harness.registry import ENVS

    out: dict[str, Any] = {}
    for env, cls in ENVS.items():
        builder = cls.data_builder
        if builder is not None and out.setdefault(builder.name, builder) is not builder:
            raise CLIError(f"two data builders are named {builder.name!r} (one declared by env {env})")
    return out


def _data_builder(what: str, builders: dict[str, Any]) -> Any:
    """The builder named ``what``, or declared by the env ``what`` (``builders``: :func:`data_builders`)."""
    from harness.registry import ENVS, did_you_mean

    if what in builders:
        return builders[what]
    if what in ENVS:
        cls = ENVS.get(what)
        if cls.data_builder is None:
            raise CLIError(f"env {what} declares no data builder (its demonstrations are made in memory); "
                           f"data builders: {', '.join(sorted(builders)) or 'none'}")
        return cls.data_builder
    raise CLIError(did_you_mean("dataset", what, sorted(builders)) + " (or an env id that declares one)")


def cmd_data(argv: Sequence[str]) -> int:
    """``harness data NAME [options]``: NAME's options come from its builder's frozen config."""
    import json

    from harness.registry import ENVS

    builders = data_builders()
    names = set(builders) | set(ENVS.names())
    # the name may stand anywhere among the options; else it is the first word that is no option
    # (preferring one that does not follow a flag, which would be that flag's value)
    words = [a for a in argv if not a.startswith("-")]
    free = [a for i, a in enumerate(argv)
            if not a.startswith("-") and (i == 0 or not argv[i - 1].startswith("-"))]
    what = next((a for a in argv if a in names), None) or next(iter(free + words), None)
    if what is None:
        if {"-h", "--help"} & set(argv):
            _data_parser(None).print_help()
            return 0
        raise CLIError(f"name a dataset: harness data NAME; valid choices: {', '.join(sorted(builders))}")
    builder = _data_builder(what, builders)
    rest = list(argv)
    rest.remove(what)
    opts = _data_parser(builder).parse_args(rest)
    config = _parse(builder.Config, opts)  # its __post_init__ rejects bad values (ValueError: exit 2)
    result = builder().build(config, quiet=opts.json)
    print(json.dumps(result.summary) if opts.json else result.text)
    return 0


def _data_parser(builder: Any) -> argparse.ArgumentParser:
    if builder is None:
        p = argparse.ArgumentParser(prog="harness data", description=DataArgs.__doc__)
        p.add_argument("what", metavar="NAME", help=f"{DATA_NAME_HELP}: {', '.join(sorted(data_builders()))}")
    else:
        p = argparse.ArgumentParser(prog=f"harness data {builder.name}",
                                    description=(builder.__doc__ or "").strip() or DataArgs.__doc__)
        _add_options(p, builder.Config)
    _add_options(p, DataArgs)
    return p


def cmd_report(args: ReportArgs) -> int:
    import tempfile

    from harness.registry import SUITES
    from harness.report.build import build_reports
    from harness.report.manifest import check_fields
    from harness.tracking import Tracker

    if args.suite:
        SUITES.get(args.suite)
    try:
        allow = check_fields(_csv(args.allow_mixed))
    except ValueError as e:
        raise CLIError(str(e)) from None
    if args.from_ and args.tracking_uri:
        raise CLIError("--from and --tracking-uri name two sources of runs; give one")
    out = Path(args.out)
    _writable_dir(out, "the output directory")
    if args.from_:
        from harness.transfer import import_runs, read_export

        read_export(Path(args.from_))  # a bad folder fails before any work
        with tempfile.TemporaryDirectory(prefix="harness-from-") as tmp:
            tracker = Tracker("sqlite:///" + str(Path(tmp) / "mlflow.db"))
            tracker.check()
            n = import_runs(tracker, Path(args.from_)).imported
            print(f"{n} runs read from the export {args.from_}")
            index = build_reports(tracker, out, suite=args.suite or None, source=f"the export `{args.from_}`",
                                  results=None, allow_mixed=allow, export=Path(args.from_))
    else:
        tracker = Tracker(args.tracking_uri or None)
        tracker.check()
        index = build_reports(tracker, out, suite=args.suite or None, allow_mixed=allow)
    print(f"report: {index}")
    return 0


def _writable_dir(path: Path, what: str) -> None:
    """Create ``path`` if needed; a CLIError naming it when it cannot be created or written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CLIError(f"cannot create {what} {path}: {e.strerror}") from None
    if not os.access(path, os.W_OK):
        raise CLIError(f"{what} {path} is not writable")


def cmd_export(args: ExportArgs) -> int:
    from harness.registry import SUITES
    from harness.resume import STAGING_ROOT
    from harness.tracking import Tracker
    from harness.transfer import check_destination, export_runs

    if not args.to:
        raise CLIError("--to is required: the folder to write the export to (e.g. results/reference)")
    if args.suite:
        SUITES.get(args.suite)
    if args.max_artifact_kb < 0:
        raise CLIError(f"--max-artifact-kb must be 0 or more, not {args.max_artifact_kb}")
    dest = Path(args.to)
    check_destination(dest)  # before the store is opened: a bad folder leaves nothing written
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    s = export_runs(tracker, dest, suite=args.suite or None, budget=args.budget or None,
                    max_artifact_bytes=args.max_artifact_kb * 1024, update=args.update,
                    resume_from=STAGING_ROOT if args.resume else None)
    done = "in the updated export" if args.update else "exported to"
    print(f"{s.runs} runs {done} {s.path} ({s.artifacts} artifacts; {s.left_out} larger than "
          f"{args.max_artifact_kb} KiB left out)"
          + (f"; {s.resumes} resume files of trainings stopped part way" if args.resume else ""))
    return 0


def cmd_import(args: ImportArgs) -> int:
    from harness.resume import RESUME_DIR, STAGING_ROOT
    from harness.tracking import Tracker
    from harness.transfer import import_runs, read_export

    if not args.src:
        raise CLIError("name the export folder: harness import DIR")
    read_export(Path(args.src))
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    s = import_runs(tracker, Path(args.src), STAGING_ROOT)
    print(f"{s.imported} runs imported into {tracker.uri}; {s.skipped} already there"
          + (f"; {s.resumed} resume files put in {STAGING_ROOT / RESUME_DIR}" if s.resumed else "")
          + (f"; {s.resume_kept} left out (the one there is as far on)" if s.resume_kept else ""))
    return 0


def cmd_rescore(args: RescoreArgs) -> int:
    from harness.registry import SUITES
    from harness.rescore import rescore_runs
    from harness.tracking import Tracker

    if not args.suite:
        raise CLIError(f"--suite is required; valid suites: {', '.join(SUITES.names())}")
    SUITES.get(args.suite)
    if args.workers < 1:
        raise CLIError(f"--workers must be at least 1, not {args.workers}")
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    s = rescore_runs(tracker, args.suite, budget=args.budget or None, force=args.force, workers=args.workers)
    if s.seconds:
        print(f"{s.rescored} runs rescored ({min(s.seconds):.0f}-{max(s.seconds):.0f} s each), {s.skipped} "
              "already exact")
    else:
        print(f"0 runs rescored, {s.skipped} already exact")
    if s.missing:
        print(f"{len(s.missing)} runs lack their stored rollouts (imported from an export?), left as "
              "they were: "
              + ", ".join(s.missing[:5]) + (" ..." if len(s.missing) > 5 else ""))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from harness.config import replace_checked  # noqa: F401  (keeps import errors out of the handler)
    from harness.protocol import ProtocolError
    from harness.registry import RegistryError
    from harness.tracking import TrackingError
    from harness.transfer import TransferError  # noqa: F401  (a ValueError: exit 2 with its line)

    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True)  # progress lines show up promptly in logs too
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["data"]:
            return cmd_data(argv[1:])
        ns = build_parser().parse_args(argv)
        handlers = {"list": (ListArgs, cmd_list), "run": (RunArgs, cmd_run), "plan": (PlanArgs, cmd_plan),
                    "report": (ReportArgs, cmd_report), "export": (ExportArgs, cmd_export),
                    "import": (ImportArgs, cmd_import), "rescore": (RescoreArgs, cmd_rescore)}
        cls, handler = handlers[ns.command]
        return handler(_parse(cls, ns))
    # data errors are ValueErrors
    except (CLIError, RegistryError, ProtocolError, TrackingError, ValueError) as e:
        msg = e.args[0] if isinstance(e, RegistryError) and e.args else str(e)
        print(f"harness: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("harness: interrupted; finished jobs are logged, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

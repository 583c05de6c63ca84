"""The ``harness`` command: list, run, report, data.

Each subcommand's options are a frozen config dataclass; its field help texts are
the ``--help``. Bad input exits with status 2 and one line, before any training.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.config import option


@dataclass(frozen=True)
class ListArgs:
    """List what is registered: methods, envs or suites (all three when omitted)."""

    what: str = option("", "methods, envs or suites")


@dataclass(frozen=True)
class RunArgs:
    """Train and evaluate a suite's grid, logging one MLflow run per job."""

    suite: str = option("", "suite to run (see `harness list suites`)")
    budget: str = option("quick", "training budget: smoke, quick or paper")
    methods: str = option("", "comma-separated subset of the suite's methods (default: all)")
    archs: str = option("", "comma-separated subset of the suite's architectures (default: all)")
    seeds: int = option(0, "number of training seeds (default: the budget's protocol, 3)")
    workers: int = option(0, "worker processes (default: the number of CPU cores)")
    tracking_uri: str = option("", "MLflow tracking URI (default: $MLFLOW_TRACKING_URI or sqlite:///results/mlflow.db)")
    rerun: bool = option(False, "run every job again, even those with a FINISHED run")
    encoder_weights: str = option("", "local file of weights for the suite's pixel encoder (e.g. ResNet-18); "
                                      "nothing is downloaded")


@dataclass(frozen=True)
class ReportArgs:
    """Rebuild every table and figure from the logged runs (never trains)."""

    suite: str = option("", "only this suite (default: every suite with runs)")
    out: str = option("reports", "output directory")
    tracking_uri: str = option("", "MLflow tracking URI (default: $MLFLOW_TRACKING_URI or sqlite:///results/mlflow.db)")


@dataclass(frozen=True)
class DataArgs:
    """Build, verify or import a demonstration dataset and print its summary."""

    what: str = option("", "which dataset: kitchen")
    demos: int = option(566, "number of scripted demonstrations (the paper's count)")
    seed: int = option(0, "generator seed")
    rebuild: bool = option(False, "build again even when a cached set exists")
    import_: str = option("", "read real demonstrations from this local path instead (D4RL/Minari .hdf5, or a "
                              "directory with observations_seq.npy, actions_seq.npy, existence_mask.npy)")
    layout: str = option("", "layout of --import: d4rl, minari or relay (default: detected)")
    name: str = option("kitchen-imported", "dataset name for --import (kitchen-real-v0 reads kitchen-imported)")
    workers: int = option(0, "worker processes for generation (default: the number of CPU cores)")
    json: bool = option(False, "print the summary as one JSON object")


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
        else:
            typ = int if f.type in (int, "int") else str
            p.add_argument(flag, dest=f.name, type=typ, default=f.default, metavar=f.name.strip("_").upper(),
                           help=help_ + (f" (default: {f.default})" if f.default not in ("", 0) else ""))


def _parse(cls: type, ns: argparse.Namespace) -> Any:
    return cls(**{f.name: getattr(ns, f.name) for f in dataclasses.fields(cls)})


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="harness", description="Behaviour-cloning benchmark harness: "
                                "train, evaluate and report the methods of 'Imitating Human Behaviour "
                                "with Diffusion Models' and your own.")
    sub = p.add_subparsers(dest="command", required=True)
    for name, cls, pos in (("list", ListArgs, ("what",)), ("run", RunArgs, ()), ("report", ReportArgs, ()),
                           ("data", DataArgs, ("what",))):
        sp = sub.add_parser(name, help=cls.__doc__.splitlines()[0], description=cls.__doc__)
        _add_options(sp, cls, pos)
    return p


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def cmd_list(args: ListArgs) -> int:
    from harness.registry import ENVS, METHODS, SUITES

    regs = {"methods": METHODS, "envs": ENVS, "suites": SUITES}
    if args.what and args.what not in regs:
        raise CLIError(f"cannot list {args.what!r}; valid choices: {', '.join(regs)}")
    for kind, reg in regs.items():
        if args.what and kind != args.what:
            continue
        if not args.what:
            print(f"{kind}:")
        for name, obj in reg.items():
            doc = getattr(obj, "description", None) or (obj.__doc__ or "").strip().splitlines()[0:1]
            doc = doc if isinstance(doc, str) else (doc[0] if doc else "")
            print(f"{'  ' if not args.what else ''}{name:<16} {doc}")
    return 0


def cmd_run(args: RunArgs) -> int:
    from harness.executor import run_grid
    from harness.protocol import expand
    from harness.registry import SUITES
    from harness.tracking import Tracker

    if not args.suite:
        raise CLIError(f"--suite is required; valid suites: {', '.join(SUITES.names())}")
    if args.workers < 0:
        raise CLIError(f"--workers must be positive, not {args.workers}")
    suite = SUITES.get(args.suite)
    jobs = expand(suite, args.budget, methods=_csv(args.methods) or None, archs=_csv(args.archs) or None,
                  seeds=args.seeds or None, encoder_weights=args.encoder_weights)
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    _prepare_envs(sorted({job.env for job in jobs}))
    print(f"suite {suite.name}, budget {args.budget}: {len(jobs)} jobs; tracking {tracker.uri}")
    summary = run_grid(jobs, tracker, workers=args.workers or None, rerun=args.rerun)
    print(f"{summary.finished} finished, {summary.failed} failed, {summary.skipped} skipped")
    return min(summary.failed, 100)


def _prepare_envs(names: list[str]) -> None:
    """Let each env build what its jobs share (the kitchen's demonstrations) once, in this process."""
    from harness.registry import ENVS

    for name in names:
        env = ENVS.get(name)()
        if hasattr(env, "prepare"):
            env.prepare()


def cmd_data(args: DataArgs) -> int:
    import json

    if args.what != "kitchen":
        raise CLIError(f"unknown dataset {args.what!r}; valid choices: kitchen")
    if args.demos <= 0:
        raise CLIError(f"--demos must be positive, not {args.demos}")
    if args.workers < 0:
        raise CLIError(f"--workers must be positive, not {args.workers}")
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", args.name):
        raise CLIError(f"--name {args.name!r}: use letters, digits, '.', '_' and '-' (it names a directory)")
    from envs.kitchen import dataset as kd

    if args.import_:
        from envs.kitchen.importers import import_dataset

        data, built = import_dataset(Path(args.import_), name=args.name, layout=args.layout), True
    else:
        data, built = kd.scripted_with_bar(args.demos, args.seed, rebuild=args.rebuild,
                                           workers=args.workers or None, quiet=args.json)
    card = kd.write_card(data, kd.data_dir() / data.name)
    summary = kd.summary(data) | {"built_now": built, "path": str(kd.data_dir() / data.name), "card": str(card)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(("built " if built else "verified cached ") + kd.summary_text(summary))
        print(f"  stored in {summary['path']}; card {card}")
    return 0


def cmd_report(args: ReportArgs) -> int:
    from harness.registry import SUITES
    from harness.report.build import build_reports
    from harness.tracking import Tracker

    if args.suite:
        SUITES.get(args.suite)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CLIError(f"cannot create the output directory {out}: {e.strerror}") from None
    if not os.access(out, os.W_OK):
        raise CLIError(f"the output directory {out} is not writable")
    tracker = Tracker(args.tracking_uri or None)
    tracker.check()
    index = build_reports(tracker, out, suite=args.suite or None)
    print(f"report: {index}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from harness.config import replace_checked  # noqa: F401  (keeps import errors out of the handler)
    from harness.protocol import ProtocolError
    from harness.registry import RegistryError
    from harness.tracking import TrackingError

    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True)  # progress lines show up promptly in logs too
    parser = build_parser()
    ns = parser.parse_args(argv)
    handlers = {"list": (ListArgs, cmd_list), "run": (RunArgs, cmd_run), "report": (ReportArgs, cmd_report),
                "data": (DataArgs, cmd_data)}
    cls, handler = handlers[ns.command]
    try:
        return handler(_parse(cls, ns))
    except (CLIError, RegistryError, ProtocolError, TrackingError, ValueError) as e:  # data errors are ValueErrors
        msg = e.args[0] if isinstance(e, RegistryError) and e.args else str(e)
        print(f"harness: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("harness: interrupted; finished jobs are logged, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The timing table: training seconds per epoch and sampling ms per action, beside the paper's times."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from envs.timing.env import KITCHEN_PAIRS, WARMUP_CALLS
from harness.registry import METHODS, REPORTS
from harness.report.context import Context, Item, write_table
from harness.report.grid import cell_order, cells, method_label, metric_cell
from harness.report.table import Cell, Column, Row, Table

PAPER = Path(__file__).parent / "paper" / "timing.csv"
COLUMNS = (
    Column("train", "Train s/epoch", "lower", 2), Column("ms", "Sampling ms", "lower", 2),
    Column("hz", "Max Hz", "higher", 0),
    Column("cpu_train", "Paper CPU s/epoch", None, 1), Column("cpu_ms", "Paper CPU ms", None, 1),
    Column("v100_train", "Paper V100 s/epoch", None, 1), Column("v100_ms", "Paper V100 ms", None, 1),
)


def paper_name(method: str, sampler: str, n_timesteps: int) -> str:
    """The paper's row name of a cell: ``diffusion_x_T50_M8``, ``diffusion_kde_T50_100samples``, ``mse``."""
    if not method.startswith("diffusion"):
        return method
    opts = {**{k: v for k, v in vars(METHODS.get(method).Sampler()).items()}, **json.loads(sampler or "{}")}
    name = f"{method}_T{n_timesteps}"
    if method == "diffusion_x":
        name += f"_M{opts['M']}"
    if method == "diffusion_kde":
        name += f"_{opts['kde_samples']}samples"
    return name


def _paper() -> dict[tuple[str, str, str], dict[str, str]]:
    with PAPER.open() as f:
        return {(r["setting"], r["architecture"], r["method"]): r for r in csv.DictReader(f)}


def _paper_cell(row: dict[str, str] | None, key: str) -> Cell:
    if row is None or not row.get(key):
        return Cell()
    try:
        return Cell(float(row[key]), math.nan, 1)
    except ValueError:
        return Cell(text=row[key])  # ">1000"


@REPORTS.register("timing")
def timing(ctx: Context) -> list[Item]:
    """Table timing: this device's training and sampling times per cell, the paper's CPU and V100 beside."""
    groups = cells(ctx.runs)
    if not groups:
        return []
    paper = _paper()
    table = Table(name="timing", title="Training and sampling times (kitchen shapes)",
                  label_columns=("Architecture", "Method"), columns=COLUMNS)
    for key in sorted(groups, key=lambda k: cell_order(ctx, k)):
        method, arch, sampler = key
        runs = groups[key]
        name = paper_name(method, sampler, int(runs[0].params.get("method_config.n_timesteps", 50) or 50))
        cpu, v100 = paper.get(("kitchen_cpu", arch, name)), paper.get(("kitchen_v100", arch, name))
        steady = "train/steady_seconds_per_epoch"
        train = metric_cell(runs, steady if all(steady in r.metrics for r in runs)
                            else "train/seconds_per_epoch", ctx)
        table.rows.append(Row((arch, method_label(key)), {
            "train": train, "ms": metric_cell(runs, "sampling_ms", ctx),
            "hz": metric_cell(runs, "max_hz", ctx), "cpu_train": _paper_cell(cpu, "train_seconds_per_epoch"),
            "cpu_ms": _paper_cell(cpu, "sampling_ms"),
            "v100_train": _paper_cell(v100, "train_seconds_per_epoch"),
            "v100_ms": _paper_cell(v100, "sampling_ms")}))
    tags = {k: sorted({r.tags.get(k, "?") for r in ctx.runs}) for k in ("device", "cpu_model", "threads")}
    precisions = sorted({r.params.get("budget.precision", "?") for r in ctx.runs})
    batches = sorted({r.params.get("budget.batch_size", "?") for r in ctx.runs}, key=lambda b: (len(b), b))
    table.notes = [
        (f"This device: {', '.join(tags['device'])}; CPU {', '.join(tags['cpu_model'])}; torch threads "
        f"{', '.join(tags['threads'])}; training precision {', '.join(precisions)}; sampling in float32."),
        (f"Training: steady-state seconds per epoch of {KITCHEN_PAIRS:,} pairs (the kitchen's default set) "
        f"at batch {' / '.join(batches)} (the paper's kitchen batch; the transformer's is 1024), from the "
        "steps after the first 10 (or a fifth). Sampling: median milliseconds per action at batch 1 over the "
        "timed calls, the environment excluded; Max Hz = 1000 / that. Untimed: building the model and data, "
        f"the first training steps and {WARMUP_CALLS} warm-up sampling calls. Diffusion-X and Diffusion-KDE "
        "share diffusion_bc's training."),
        ("Paper: the appendix's training and sampling times (Pearce et al., ICLR 2023; "
        "envs/timing/paper/), on the authors' CPU and V100, reference data, not results of this harness."),
    ]
    return [write_table(ctx, table, ctx.runs)]

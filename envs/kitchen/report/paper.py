"""Each kitchen table beside the paper's published values (``envs/kitchen/paper/``, reference data)."""

from __future__ import annotations

import csv
import functools
import math

from envs.kitchen.report.common import (
    MAIN,
    PAPER_DIR,
    TASKS_COLS,
    TIME_COLS,
    cell_label,
    ordered,
    table_labels,
)
from harness.registry import REPORTS
from harness.report.context import Context, Item, write_table
from harness.report.grid import metric_cell
from harness.report.table import Cell, Column, Row, Table


def same_w(paper_w: str, w: str) -> bool:
    if w == "demonstrations":
        return paper_w == "human"
    try:
        return float(paper_w) == float(w)
    except ValueError:
        return False


# --- paper vs this run ------------------------------------------------------------------------
PAPER_COLS = (Column("paper", "Paper", None, 3), Column("run", "This run", None, 3),
              Column("diff", "This run - paper", None, 3))


PAPER_NOTE = ("Paper: the published value (Pearce et al., ICLR 2023; envs/kitchen/paper/, transcribed as "
              "reference data), obtained on 566 human demonstrations at the paper's budget. This run: this "
              "harness's runs, on the dataset and budget named below; the difference is not a test of the "
              "method at another budget.")


PAPER_MAIN = {"tasks_ge_4": "tasks_ge4", "tasks_wasserstein": "tasks_wasserstein",
              "tasks_wasserstein_counts": "tasks_wasserstein",
              "time_wasserstein": "time_wasserstein", "state_wasserstein": "state_wasserstein",
              "density": "density", "coverage": "coverage"}


PAPER_TASKS = {"tasks_mean": "tasks_completed", **{f"tasks_ge_{k}": f"tasks_ge{k}" for k in range(1, 6)}}


PAPER_TIME = {f"time_wasserstein/{k}": f"task{k}" for k in range(1, 5)}


@functools.cache
def paper_rows(name: str) -> list[dict[str, str]]:
    with (PAPER_DIR / name).open() as f:
        return list(csv.DictReader(f))


def paper_num(row: dict[str, str] | None, key: str) -> float:
    if row is None or not row.get(key, ""):
        return math.nan
    return float(row[key])


def paper_row(label: tuple[str, ...], run: Cell, paper: float) -> Row:
    diff = Cell(run.mean - paper, math.nan, 1) if not (run.empty or math.isnan(paper)) else Cell()
    return Row(label, {"paper": Cell(paper, math.nan, 1) if not math.isnan(paper) else Cell(), "run": run,
                       "diff": diff})


@REPORTS.register("kitchen_paper")
def kitchen_paper(ctx: Context) -> list[Item]:
    """Table: the paper's kitchen values beside this run's, cell by cell."""
    if not ctx.runs:
        return []
    tables = {"kitchen_main.csv": (PAPER_MAIN, MAIN), "kitchen_tasks.csv": (PAPER_TASKS, TASKS_COLS),
              "kitchen_time_wasserstein.csv": (PAPER_TIME, TIME_COLS)}
    cmp = Table(name="kitchen_paper", title="Kitchen: the paper's values beside this run's",
                label_columns=("Architecture", "Method", "Metric"), columns=PAPER_COLS,
                notes=[*table_labels(ctx, ctx.runs), PAPER_NOTE])
    for key, rs in ordered(ctx):
        method, arch, _ = key
        for fname, (mapping, columns) in tables.items():
            ref = next((p for p in paper_rows(fname) if p["architecture"] == arch and p["method"] == method),
                       None)
            for col in columns:
                if col.key not in mapping or (fname != "kitchen_main.csv" and col.key in PAPER_MAIN):
                    continue  # each metric once: from the main table where it is there
                cmp.rows.append(paper_row((*cell_label(key), col.title), metric_cell(rs, col.key, ctx),
                                          paper_num(ref, mapping[col.key])))
    return [write_table(ctx, cmp, ctx.runs)]

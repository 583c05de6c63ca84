"""The paper's kitchen tables: the main table grouped by architecture (Tasks>=4, Tasks / Time / State
Wasserstein, Density, Coverage), the task-completion table (Tasks>=1..5), the time Wasserstein per number of
tasks, and the guidance table (suite ``kitchen-cfg``)."""

from __future__ import annotations

import json

from envs.kitchen.report.common import (
    CFG_FIRST,
    CFG_NOTE,
    DEFINITIONS,
    MAIN,
    RUNS,
    TASKS_COLS,
    TASKS_NOTE,
    TIME_COLS,
    TIME_NOTE,
    dataset_card,
    dataset_facts,
    export_facts,
    metric_table,
    table_labels,
)
from envs.kitchen.report.paper import PAPER_COLS, PAPER_NOTE, paper_num, paper_row, paper_rows, same_w
from harness.registry import REPORTS
from harness.report.carried import carries
from harness.report.context import Context, Item, write_table
from harness.report.grid import metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord


# --- tables -----------------------------------------------------------------------------------
@REPORTS.register("kitchen_main")
@carries(export_facts)
def kitchen_main(ctx: Context) -> list[Item]:
    """The kitchen main table (Tasks>=4, Tasks / Time / State W, density, coverage) and the dataset card."""
    if not ctx.runs:
        return []
    table, _ = metric_table(ctx, "kitchen_main", "Kitchen: tasks, and Wasserstein, density and coverage "
                             "against the demonstrations", MAIN, [DEFINITIONS])
    items = [write_table(ctx, table, ctx.runs)]
    card = dataset_card(ctx)
    if card:
        items.append(card)
    return items


@REPORTS.register("kitchen_tasks")
@carries(export_facts)
def kitchen_tasks(ctx: Context) -> list[Item]:
    """Table: tasks completed per rollout, Tasks>=1..5."""
    if not ctx.runs:
        return []
    table, _ = metric_table(ctx, "kitchen_tasks", "Kitchen: tasks completed per rollout", TASKS_COLS,
                             [TASKS_NOTE])
    return [write_table(ctx, table, ctx.runs)]


@REPORTS.register("kitchen_time")
def kitchen_time(ctx: Context) -> list[Item]:
    """Table: time Wasserstein per number of tasks."""
    if not ctx.runs:
        return []
    table, _ = metric_table(ctx, "kitchen_time_wasserstein", "Kitchen: time Wasserstein per number of tasks",
                             TIME_COLS, [TIME_NOTE], reference=False)
    return [write_table(ctx, table, ctx.runs)]


@REPORTS.register("kitchen_cfg")
@carries(export_facts)
def kitchen_cfg(ctx: Context) -> list[Item]:
    """Table: kitchen guidance sweep (Tasks>=4, first task completed) and its paper comparison."""
    if not ctx.runs:
        return []
    cols = (Column("tasks_ge_4", "Tasks>=4", "higher", 2),
            *(Column(f"first/{t}", f"{t} first (%)", None, 1) for t in CFG_FIRST),
            Column("first/other", "other or none first (%)", None, 1), RUNS)
    table = Table(name="kitchen_cfg",
                  title="Kitchen: classifier-free guidance, Tasks>=4 and the first task completed",
                  label_columns=("Guidance w",), columns=cols,
                  notes=[*table_labels(ctx, ctx.runs), CFG_NOTE, *overrides_note(ctx, ctx.runs)])
    by_w: dict[float, list[RunRecord]] = {}
    for r in ctx.runs:
        by_w.setdefault(float(json.loads(r.tags.get("sampler", "{}")).get("w", 0.0)), []).append(r)

    def shares(m: dict[str, float]) -> dict[str, float]:
        out = {f"first/{t}": 100 * m.get(f"first/{t}", 0.0) for t in CFG_FIRST}
        out["first/other"] = 100 - sum(out.values())
        return out

    for w, rs in sorted(by_w.items()):
        per = [shares(r.metrics) for r in rs]
        table.rows.append(Row((f"{w:g}",), {"tasks_ge_4": metric_cell(rs, "tasks_ge_4", ctx),
                                            **{k: Cell.of([p[k] for p in per]) for k in per[0]},
                                            "runs": Cell(text=str(len(rs)))}))
    facts = dataset_facts(ctx)
    full = facts.values["demonstrations"] if facts is not None else {}
    if "tasks_ge_4" in full and all(f"first/{t}" in full for t in CFG_FIRST):
        table.rows.append(Row(("demonstrations",), {"tasks_ge_4": Cell.of([full["tasks_ge_4"]]),
                                                    **{k: Cell.of([v]) for k, v in shares(full).items()},
                                                    "runs": Cell(text="")}, ranked=False))
    items = [write_table(ctx, table, ctx.runs)]
    paper = paper_rows("kitchen_cfg.csv")
    cmp = Table(name="kitchen_cfg_paper", title="Kitchen guidance: the paper's values beside this run's",
                label_columns=("Guidance w", "Metric"), columns=PAPER_COLS, notes=[PAPER_NOTE])
    for row in table.rows:
        w = row.label[0]
        ref = next((p for p in paper if same_w(p["guidance_w"], w)), None)
        for col, pkey in (("tasks_ge_4", "tasks_ge4"), ("first/microwave", "first_microwave_pct"),
                          ("first/kettle", "first_kettle_pct"),
                          ("first/bottom burner", "first_bottom_burner_pct"),
                          ("first/other", "first_other_or_failure_pct")):
            title = next(c.title for c in cols if c.key == col)
            cmp.rows.append(paper_row((w, title), row.cells.get(col, Cell()), paper_num(ref, pkey)))
    items.append(write_table(ctx, cmp, ctx.runs))
    return items

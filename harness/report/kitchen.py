"""Kitchen reports: tasks completed per rollout, per method, beside the dataset card."""

from __future__ import annotations

from collections import defaultdict

from harness.report.build import Context, Item, builder, write_table
from harness.report.table import Cell, Column, Row, Table


@builder("kitchen_tasks")
def kitchen_tasks(ctx: Context) -> list[Item]:
    cells: dict[tuple[str, str, str], list] = defaultdict(list)
    for r in ctx.runs:
        cells[(r.tags.get("method", "?"), r.tags.get("arch", "?"), r.tags.get("sampler", "{}"))].append(r)
    if not cells:
        return []
    table = Table(
        name="kitchen_tasks", title="Kitchen: tasks completed per rollout",
        label_columns=("Method", "Architecture"),
        columns=(Column("tasks", "Tasks (mean)", "higher"),
                 *(Column(f"ge{k}", f"Tasks>={k}", "higher") for k in range(1, 5)),
                 Column("runs", "Runs", None, 0)),
        notes=[("Each run: 100 rollouts of 280 steps from fixed reset seeds (rollout i: seed 1000000 + i); "
                "a task counts once, when its object is within 0.3 (L2) of its goal.")],
    )
    for (method, arch, sampler), rs in sorted(cells.items()):
        label = method if sampler in ("{}", "") else f"{method} {sampler}"
        table.rows.append(Row((label, arch), {
            "tasks": Cell.of([r.metrics["tasks_mean"] for r in rs]),
            **{f"ge{k}": Cell.of([r.metrics[f"tasks_ge_{k}"] for r in rs]) for k in range(1, 5)},
            "runs": Cell(text=str(len(rs)))}))
    items = [write_table(ctx, table, ctx.runs)]
    card = _dataset_card(ctx)
    if card:
        items.append(card)
    return items


def _dataset_card(ctx: Context) -> Item | None:
    """Render the card of the dataset the runs trained on (from the local cache), if it is here."""
    from envs.kitchen import dataset as kd

    names = sorted({r.tags.get("dataset", "") for r in ctx.runs} - {""})
    for name in names:
        try:
            data = kd.load(kd.data_dir() / name)
        except kd.DatasetError:
            continue
        md = kd.write_card(data, ctx.out_dir)
        files = [md.with_suffix(".png"), md, md.with_suffix(".pdf")]
        return Item(f"Kitchen dataset card: {name}", files, ctx.suite.name, ctx.budget,
                    [f"{name} ({data.fingerprint})"], [])
    return None

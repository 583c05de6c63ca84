"""The didactic CFG grid world: the guided policy at state 1, closed form beside learnt, per w."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from harness.registry import REPORTS
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import metric_cell
from harness.report.table import Cell, Column, Row, Table


@REPORTS.register("gridworld_cfg")
def gridworld_cfg(ctx: Context) -> list[Item]:
    """Table and figure: p(turn right | o1) under guidance weight w, closed form beside learnt."""
    plt = pyplot()
    by_w: dict[float, list] = defaultdict(list)
    for r in ctx.runs:
        by_w[r.metrics["w"]].append(r)
    if not by_w:
        return []
    ws = sorted(by_w)
    table = Table(
        name="gridworld_cfg", title="Grid world: p(turn right | o1) under classifier-free guidance weight w",
        label_columns=("w",),
        columns=(Column("closed", "Closed form", None), Column("learnt", "Learnt model", None),
                 Column("err", "Abs. difference", "lower"), Column("runs", "Runs", None, 0)),
        notes=[(f"Closed form: p_w(a|o1) proportional to p(a|o1) p(o1|a)^w with p(o1|right) = "
               f"{by_w[ws[0]][0].metrics['p_o1_given_right']:.3f} and p(o1|straight) = "
               f"{by_w[ws[0]][0].metrics['p_o1_given_straight']:.3f} (0.9/2.9). Learnt: a categorical "
               "policy (discretised, 3 bins) trained with observation dropout 0.1 on the demonstrations, "
               "guided in logit space, share of sampled right turns at state 1.")],
    )
    for w in ws:
        rs = by_w[w]
        table.rows.append(Row((f"{w:g}",), {
            "closed": Cell(rs[0].metrics["guided_p_right_o1"], 0.0, 1),
            "learnt": metric_cell(rs, "learnt_p_right_o1", ctx),
            "err": metric_cell(rs, "abs_error", ctx),
            "runs": Cell(text=str(len(rs)))}))
    items = [write_table(ctx, table, ctx.runs)]
    fig, ax = plt.subplots(figsize=(4.2, 3.0))
    grid = np.linspace(0, max(ws), 200)
    o1r, o1s = by_w[ws[0]][0].metrics["p_o1_given_right"], by_w[ws[0]][0].metrics["p_o1_given_straight"]
    p = 0.1 * o1r**grid / (0.1 * o1r**grid + 0.9 * o1s**grid)
    ax.plot(grid, p, color="k", lw=1.2, label="closed form")
    learnt = [Cell.of([r.metrics["learnt_p_right_o1"] for r in by_w[w]]) for w in ws]
    ax.errorbar(ws, [c.mean for c in learnt], yerr=[c.se for c in learnt], fmt="o", color="crimson",
                capsize=3, label="learnt model")
    ax.set(xlabel="guidance weight w", ylabel="p(turn right | o1)", ylim=(0, 1.02))
    ax.legend(fontsize=8)
    ax.set_title(f"Grid world CFG (budget {ctx.budget})", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "gridworld_cfg")
    items.append(figure_item(ctx, "Grid world: guided policy at state 1 against w", files, ctx.runs))
    return items

"""The cost-quality frontier (suite ``kitchen-cost``): each sampler's ms per action beside its Tasks>=4,
tasks and State W."""

from __future__ import annotations

import json
import math

import numpy as np

from envs.kitchen.report.common import RUNS, cell_label, ordered, state_w_note, table_labels
from harness.registry import REPORTS
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import Key, method_label, metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord

COST_COLS = (Column("sampling_ms", "ms per action", "lower", 2), Column("max_hz", "Max Hz", "higher", 0),
             Column("tasks_ge_4", "Tasks>=4", "higher", 2), Column("tasks_mean", "Tasks", "higher", 2),
             Column("state_wasserstein", "State W", "lower", 3),
             Column("tasks_ge_4_per_ms", "Tasks>=4 per ms", "higher", 4), RUNS)


COST_NOTE = ("ms per action: the median of the suite's timed calls at batch 1 (one observation of the "
             "held-out demonstrations, one action, after warm-up calls; the environment excluded), on the "
             "device and threads recorded with each run. Every diffusion row samples one trained model "
             "(`model_from_run` names the run that trained it). steps: denoising steps of a respaced "
             "schedule (Nichol & Dhariwal 2021); DDIM: the deterministic sampler of the same model (Song et "
             "al. 2021); M: Diffusion-X's extra steps at tau = 1; kde_samples: Diffusion-KDE's candidates "
             "per action; flow: flow matching (its own model, trained here) with that many Euler steps.")


def _cost_label(key: Key, run: RunRecord) -> str:
    """A point's short name: T=10 (denoising steps), M=4, KDE 16, mse."""
    opts = json.loads(key[2] or "{}")
    if key[0] == "diffusion_x":
        return f"M={opts.get('M', 8)}"
    if key[0] == "diffusion_kde":
        return f"KDE {opts.get('kde_samples', 100)}"
    if key[0] == "diffusion_bc":
        steps = opts.get("steps") or run.params.get("method_config.n_timesteps", "?")
        return f"DDIM {steps}" if opts.get("scheme") == "ddim" else f"T={steps}"
    if key[0] == "flow_matching":
        return f"flow {opts.get('steps', 10)}"
    return method_label(key)


@REPORTS.register("kitchen_cost_quality")
def kitchen_cost_quality(ctx: Context) -> list[Item]:
    """Table and figure: each sampler's ms per action at batch 1 against its Tasks>=4 and State W."""
    timed = [(k, rs) for k, rs in ordered(ctx) if all("sampling_ms" in r.metrics for r in rs)]
    if not timed:
        return []
    # within a method, its samplers from the cheapest to the costliest
    order = {m: i for i, m in enumerate(dict.fromkeys(k[0] for k, _ in timed))}
    groups = dict(sorted(timed, key=lambda kv: (order[kv[0][0]], float(np.mean([r.metrics["sampling_ms"]
                                                                                 for r in kv[1]])))))
    table = Table(name="kitchen_cost_quality", title="Kitchen: sampling cost against quality",
                  label_columns=("Architecture", "Method"), columns=COST_COLS,
                  notes=[*table_labels(ctx, ctx.runs), COST_NOTE, state_w_note(ctx.runs)[1],
                         *overrides_note(ctx, ctx.runs)])
    for key, rs in groups.items():
        # the logged metrics; then derived, count
        row = {c.key: metric_cell(rs, c.key, ctx) for c in COST_COLS[:-2]}
        row["tasks_ge_4_per_ms"] = Cell.of([r.metrics["tasks_ge_4"] / r.metrics["sampling_ms"] for r in rs])
        table.rows.append(Row(cell_label(key), row | {"runs": Cell(text=str(len(rs)))}))
    runs = [r for rs in groups.values() for r in rs]
    items = [write_table(ctx, table, runs)]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    colors = {"mse": "black", "diffusion_bc": "tab:blue", "diffusion_x": "tab:orange",
              "diffusion_kde": "tab:green", "flow_matching": "tab:purple"}
    protocol = state_w_note(runs)[0]
    for ax, (metric, title) in zip(axes, (("tasks_ge_4", "Tasks>=4 (higher is better)"),
                                          ("state_wasserstein", f"State W, {protocol} (lower is better)")),
                                   strict=True):
        for key, rs in groups.items():
            x = np.array([r.metrics["sampling_ms"] for r in rs])
            y = np.array([r.metrics.get(metric, math.nan) for r in rs])
            ax.errorbar(x.mean(), y.mean(), yerr=y.std(ddof=1) / math.sqrt(len(y)) if len(y) > 1 else None,
                        marker="o", ms=5, color=colors.get(key[0], "tab:gray"), capsize=2)
            ax.annotate(_cost_label(key, rs[0]), (x.mean(), y.mean()), fontsize=6, xytext=(3, 3),
                        textcoords="offset points")
        ax.set(xscale="log", xlabel="ms per action at batch 1 (log scale)", title=title)
    handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=m) for m, c in colors.items()
               if any(k[0] == m for k in groups)]
    axes[0].legend(handles=handles, fontsize=7)
    fig.suptitle(f"Kitchen: what each sampler costs and buys (budget {ctx.budget}; mean over seeds)",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_cost_quality")
    items.append(figure_item(ctx, "Kitchen: sampling cost against quality", files, runs))
    return items

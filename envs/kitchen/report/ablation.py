"""The diffusion study's reports (suite ``kitchen-ablate``): the ablation table and its learning curves.

Each row is one setting: a method on the MLP sieve with what its runs changed from the paper's setting (the
method's config defaults and the suite's budget), read from the runs' recorded params, so a row names the
factor it changes. Columns: tasks per rollout, Tasks>=4, State W, density, coverage, the open-loop mean |a| of
the model's samples on held-out demonstration windows (``envs.kitchen.openloop``) beside the demonstrator's,
the rollouts' mean |a|, and the step of the first completed task; each with its 95% bootstrap interval where
the runs give one (over seeds and rollouts for the per-rollout metrics, over seeds otherwise). The diffusion
rows also give alpha_bar_T, what the noisiest training input keeps of the action.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict

import numpy as np

from envs.kitchen.report.figures import aligned_curves
from harness.registry import METHODS, REPORTS
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import departures, metric_cell
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord

COLUMNS = (
    Column("tasks_mean", "Tasks", "higher", 2),
    Column("tasks_ge_4", "Tasks>=4", "higher", 2),
    Column("state_wasserstein", "State W", "lower", 3),
    Column("density", "Density", "higher", 2),
    Column("coverage", "Coverage", "higher", 2),
    Column("openloop/mean_abs", "open-loop mean abs(a)", None, 3),
    Column("rollout/mean_abs_action", "rollout mean abs(a)", None, 3),
    Column("first_task_step", "first-task step", "lower", 0),
    Column("alpha_bar_T", "alpha_bar_T", None, 3),
    Column("runs", "Runs", None, 0),
)
NOTE = ("One factor changed at a time from the paper's setting (the first row of each method); `setting` "
        "names what its runs changed. Open-loop mean abs(a): the mean |a| of one sample per held-out "
        "demonstration window (512 windows of the validation demonstrations), against the demonstrator's "
        "{demo}; rollout mean abs(a): over every action of the 100 rollouts. first-task step: the mean step "
        "at which a rollout completed its first task (280, the episode's end, for one that completed none). "
        "alpha_bar_T: what the noisiest training input keeps of the action's variance (sqrt of it: of its "
        "scale). Intervals: 95% bootstrap, over seeds and rollouts where each rollout has the metric, else "
        "over seeds (none for one seed).")


def setting(ctx: Context, run: RunRecord) -> str:
    """What ``run`` changed from its method's paper setting: method-config fields other than the defaults and
    budget fields other than the suite's budget with the method's own paper changes (``ABLATION_PAPER``: the
    K-Means+residual's fixed lr 1e-4), as ``k=v`` (``paper`` for none)."""
    from envs.kitchen.suite import ABLATION_PAPER  # here: registering the suites loads this module

    paper = dataclasses.replace(ctx.suite.budget(ctx.budget), **ABLATION_PAPER.get(run.tags["method"], {}))
    return departures(run.params, paper, run.tags["method"]) or "paper"


def rows(ctx: Context) -> list[tuple[tuple[str, str], list[RunRecord]]]:
    """The runs by (method, setting), in the suite's method order, each method's paper setting first."""
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in sorted(ctx.runs, key=lambda r: int(r.tags.get("seed", 0))):
        groups[(r.tags["method"], setting(ctx, r))].append(r)
    methods = ctx.suite.methods()
    return sorted(groups.items(), key=lambda kv: (methods.index(kv[0][0]) if kv[0][0] in methods else 99,
                                                 kv[0][1] != "paper", kv[0][1]))


def alpha_bar_T(run: RunRecord) -> float:
    """alpha_bar at tau = T of a diffusion run's schedule, from its recorded config
    (NaN for another method)."""
    cls = METHODS.get(run.tags["method"])
    fields = {f.name: f.default for f in dataclasses.fields(cls.Config)}
    if "schedule" not in fields:
        return math.nan
    from methods.diffusion import Schedule

    names = ("schedule", "beta_min", "beta_max", "n_timesteps")
    cfg = {k: type(fields[k])(run.params[f"method_config.{k}"]) for k in names
           if f"method_config.{k}" in run.params}
    return float(Schedule(cls.Config(**cfg)).alpha_bar[-1])


@REPORTS.register("kitchen_ablation")
def kitchen_ablation(ctx: Context) -> list[Item]:
    """Table: every setting of the diffusion study with its scores and diagnostics."""
    groups = rows(ctx)
    if not groups:
        return []
    demo = [r.metrics["openloop/demo_mean_abs"] for r in ctx.runs if "openloop/demo_mean_abs" in r.metrics]
    table = Table(name="kitchen_ablation", title=f"Kitchen: the diffusion study (budget {ctx.budget})",
                  label_columns=("Method", "Setting"), columns=COLUMNS, intervals=True,
                  notes=[NOTE.format(demo=f"{np.mean(demo):.3f}" if demo else "(not logged)")])
    for (method, label), rs in groups:
        cells = {c.key: metric_cell(rs, c.key, ctx) for c in COLUMNS[:-2]}
        ab = alpha_bar_T(rs[0])
        cells["alpha_bar_T"] = Cell.of([ab]) if not math.isnan(ab) else Cell(text="")
        cells["runs"] = Cell(text=str(len(rs)))
        table.rows.append(Row((method, label), cells))
    return [write_table(ctx, table, [r for _, rs in groups for r in rs])]


@REPORTS.register("kitchen_ablation_curves")
def kitchen_ablation_curves(ctx: Context) -> list[Item]:
    """Figure: tasks per rollout and Tasks>=4 against training samples, one line per setting
    (mean over seeds)."""
    groups = rows(ctx)
    metrics = (("tasks_mean", "tasks per rollout"), ("tasks_ge_4", "Tasks>=4"))
    plt = pyplot()
    fig, axes = plt.subplots(1, len(metrics), figsize=(11, 4))
    drawn = []
    colors = plt.cm.tab20(np.linspace(0, 1, max(len(groups), 2)))
    for ((method, label), rs), color in zip(groups, colors, strict=False):
        for ax, (metric, _) in zip(axes, metrics, strict=True):
            curve = aligned_curves(rs, metric, {r.run_id: dict(ctx.tracker.curve(r.run_id, metric))
                                                for r in rs})
            if curve is None:
                continue
            xs, ys = curve
            ax.plot(xs, ys.mean(0), color=color, marker="o", ms=3, lw=1.2, label=f"{method}: {label}",
                    ls="-" if method == "diffusion_bc" else "--")
            drawn += rs
    if not drawn:
        pyplot().close(fig)
        return []
    for ax, (_, title) in zip(axes, metrics, strict=True):
        ax.set(xscale="log", xlabel="training samples", title=title)
    axes[0].legend(fontsize=5)
    fig.suptitle(f"Kitchen: the diffusion study's learning curves (budget {ctx.budget}; mean over seeds)",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_ablation_curves")
    return [figure_item(ctx, "Kitchen: the diffusion study's learning curves", files,
                        list({r.run_id: r for r in drawn}.values()))]

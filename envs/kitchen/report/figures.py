"""The kitchen's figures: time to complete 1..4 tasks, a scatter matrix of the 9 action dimensions sampled
from diffusion_bc along one rollout, and the learning curves."""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from envs.kitchen.report.common import cell_label, dataset_facts, export_facts, ordered
from harness.registry import REPORTS
from harness.report.carried import carries
from harness.report.context import Context, Item, figure_item
from harness.report.figures import pyplot, save_figure
from harness.report.grid import cells
from harness.tracking import RunRecord


# --- figures ----------------------------------------------------------------------------------
def _completions(ctx: Context, rs: Sequence[RunRecord]) -> list[list[int]]:
    """Completion steps of every rollout of the runs (from their rollouts.json artifacts)."""
    out = []
    for r in rs:
        log = json.loads(ctx.artifact(r, "rollouts.json").read_text())
        out.extend([[int(s) for _, s in ro["completed"]] for ro in log["rollouts"]])
    return out


@REPORTS.register("kitchen_time_figure")
@carries(export_facts)
def kitchen_time_figure(ctx: Context) -> list[Item]:
    """Figure: time to complete 1-4 tasks, mse and diffusion_x (transformer) against the demonstrations."""
    plt = pyplot()
    facts = dataset_facts(ctx)
    groups = cells(ctx.runs)
    wanted = [(k, groups[k]) for k in sorted(groups)
              if k[1] == "transformer" and k[0] in ("mse", "diffusion_x")]
    if facts is None or "completion_steps" not in facts.values or not wanted:
        return []
    demo = facts.values["completion_steps"]
    series = [(cell_label(k)[1], _completions(ctx, rs), rs) for k, rs in wanted]
    bins = np.arange(0, 281, 10)
    fig, axes = plt.subplots(1, 4, figsize=(12, 2.8), sharey=True)
    for n, ax in enumerate(axes, 1):
        ax.hist([s[n - 1] for s in demo if len(s) >= n], bins=bins, density=True, color="0.75",
                label="demonstrations")
        for (label, steps, _), color in zip(series, ("tab:blue", "tab:red"), strict=False):
            x = [s[n - 1] for s in steps if len(s) >= n]
            if x:
                ax.hist(x, bins=bins, density=True, histtype="step", lw=1.6, color=color,
                        label=f"{label} ({len(x)} rollouts)")
            ax.set_title(f"{n} task{'s' if n > 1 else ''} completed", fontsize=9)
        ax.set_xlabel("env step")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("density")
    fig.suptitle(f"Kitchen: time to complete 1-4 tasks (transformer, all seeds, budget {ctx.budget})",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_time_to_complete")
    return [figure_item(ctx, "Kitchen: time to complete 1-4 tasks", files,
                        [r for _, _, rs in series for r in rs])]


ACTION_STEPS = (0, 50, 100, 150, 200, 250)


N_ACTION_SAMPLES = 200


@REPORTS.register("kitchen_actions_figure")
def kitchen_actions_figure(ctx: Context) -> list[Item]:
    """9 x 9 scatter matrix of diffusion_bc's action samples at six timesteps of its first rollout."""
    from methods.base import load_checkpoint

    plt = pyplot()

    groups = cells(ctx.runs)
    # a run imported from an export (`harness import`, `report --from`) has no checkpoint: not drawn
    keys = [k for k in groups if k[0] == "diffusion_bc"
            and any(ctx.has_artifact(r, "model.pt") and ctx.has_artifact(r, "rollouts.npz")
                    for r in groups[k])]
    if not keys:
        return []
    key = min(keys, key=lambda k: ({"mlp_sieve": 0, "transformer": 1}.get(k[1], 2), k))
    run = next(r for r in groups[key]
               if ctx.has_artifact(r, "model.pt") and ctx.has_artifact(r, "rollouts.npz"))
    model = load_checkpoint(ctx.artifact(run, "model.pt"))
    with np.load(ctx.artifact(run, "rollouts.npz")) as z:
        states = z["states"][0]
    history = model.obs_shape[0]
    samples = []
    for t in ACTION_STEPS:
        obs = np.stack([states[max(t - h, 0)] for h in range(history - 1, -1, -1)])[None].astype(np.float32)
        samples.append(model.sample(obs, n=N_ACTION_SAMPLES, seed=t)[0])
    d = samples[0].shape[1]
    colors = plt.cm.viridis(np.linspace(0, 0.95, len(ACTION_STEPS)))
    fig, axes = plt.subplots(d, d, figsize=(11, 11))
    for i in range(d):
        for j in range(d):
            ax = axes[i, j]
            for s, c in zip(samples, colors, strict=True):
                if i == j:
                    ax.hist(s[:, i], bins=25, range=(-1, 1), color=c, alpha=0.5)
                else:
                    ax.scatter(s[:, j], s[:, i], s=1.5, color=c, alpha=0.5, linewidths=0, rasterized=True)
            ax.set(xlim=(-1, 1), xticks=[], yticks=[])
            if i != j:
                ax.set_ylim(-1, 1)
            if i == d - 1:
                ax.set_xlabel(f"a{j}", fontsize=7)
            if j == 0:
                ax.set_ylabel(f"a{i}", fontsize=7)
    handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=f"t={t}")
               for t, c in zip(ACTION_STEPS, colors, strict=True)]
    fig.legend(handles=handles, loc="upper right", fontsize=8)
    fig.suptitle(f"Kitchen: {N_ACTION_SAMPLES} diffusion_bc ({key[1]}, seed {run.tags.get('seed')}) action "
                 f"samples at six timesteps of rollout 0 (budget {ctx.budget})", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.93, 0.97))
    files = save_figure(fig, ctx.out_dir / "kitchen_action_samples", dpi=100)
    return [figure_item(ctx, "Kitchen: diffusion_bc action samples along a rollout", files, [run])]


def aligned_curves(rs: Sequence[RunRecord], metric: str,
                   stepped: dict[str, dict[int, float]]) -> tuple[list[int], np.ndarray] | None:
    """The runs' ``metric`` curves (``stepped``: run id to {samples: value}), each closed by the run's final
    value, on the points every run with a curve has: (xs, one row per run); None where none has one."""
    curves = []
    for r in rs:  # a run logged without a curve is left out of the line
        pts = dict(stepped[r.run_id])
        if pts and metric in r.metrics and "train/samples" in r.metrics:
            pts[int(r.metrics["train/samples"])] = r.metrics[metric]
        if pts:
            curves.append(pts)
    xs = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
    return (xs, np.array([[c[x] for x in xs] for c in curves])) if xs else None


CURVE_METRICS = (("tasks_mean", "tasks per rollout"), ("tasks_ge_4", "Tasks>=4"),
                 ("train/loss", "training loss"), ("val_loss", "validation loss (held-out demonstrations)"))


#: the curves drawn as lines on a log scale (logged often), not as evaluation points
LOSSES = ("train/loss", "val_loss")


@REPORTS.register("kitchen_learning_curves")
def kitchen_learning_curves(ctx: Context) -> list[Item]:
    """Figure: tasks per rollout, Tasks>=4, the training and validation losses against training samples, one
    line per cell (mean over seeds), the seeds' range as a band; from the runs' stepped metrics."""
    # each run's stepped metrics, read from the store once
    stepped = {r.run_id: {m: dict(ctx.tracker.curve(r.run_id, m)) for m, _ in CURVE_METRICS}
               for r in ctx.runs}
    groups = {k: rs for k, rs in ordered(ctx) if any(stepped[r.run_id]["tasks_mean"] for r in rs)}
    if not groups:
        return []
    plt = pyplot()
    fig, axes = plt.subplots(1, len(CURVE_METRICS), figsize=(5 * len(CURVE_METRICS), 3.6))
    for (key, rs), color in zip(groups.items(), plt.cm.tab20(np.linspace(0, 1, max(len(groups), 2))),
                                strict=False):
        for ax, (metric, _) in zip(axes, CURVE_METRICS, strict=True):
            curve = aligned_curves(rs, metric, {r.run_id: stepped[r.run_id][metric] for r in rs})
            if curve is None:
                continue
            xs, ys = curve
            ax.plot(xs, ys.mean(0), color=color, lw=1.4, marker=None if metric in LOSSES else "o", ms=3,
                    label=" ".join(cell_label(key)))
            ax.fill_between(xs, ys.min(0), ys.max(0), color=color, alpha=0.2, lw=0)
    for ax, (metric, title) in zip(axes, CURVE_METRICS, strict=True):
        ax.set(xscale="log", xlabel="training samples", title=title)
        if metric in LOSSES:
            ax.set_yscale("log")
    axes[0].legend(fontsize=6)
    fig.suptitle(f"Kitchen: learning curves (mean over seeds, band: their range; budget {ctx.budget})",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_learning_curves")
    return [figure_item(ctx, "Kitchen: learning curves", files, [r for rs in groups.values() for r in rs])]

"""Claw reports: the metrics table and the methods figure (true p(a|o), then each method's samples)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from harness.report.build import Context, Item, builder, datasets_of, write_table
from harness.report.figures import save_figure
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord

COLUMNS = (
    Column("valid_share", "Valid grabs", "higher"),
    Column("mode_coverage", "Toys covered", "higher"),
    Column("wasserstein", "Wasserstein to p(a|o)", "lower"),
)


def cells(runs: list[RunRecord]) -> dict[tuple[str, str, str], list[RunRecord]]:
    """Runs grouped by grid cell (method, architecture, sampler), in the suite's order."""
    out: dict[tuple[str, str, str], list[RunRecord]] = defaultdict(list)
    for r in sorted(runs, key=lambda r: int(r.tags.get("seed", 0))):
        out[(r.tags["method"], r.tags["arch"], r.tags.get("sampler", "{}"))].append(r)
    return out


def _cell_order(ctx: Context, key: tuple[str, str, str]) -> tuple[int, int, str]:
    methods, archs = ctx.suite.methods(), ctx.suite.archs()
    m, a, s = key
    return (methods.index(m) if m in methods else 99, archs.index(a) if a in archs else 99, s)


def _label(key: tuple[str, str, str]) -> tuple[str, str]:
    m, a, s = key
    return (m if s in ("{}", "") else f"{m} {s}", a)


@builder("claw_metrics")
def claw_metrics(ctx: Context) -> list[Item]:
    groups = cells(ctx.runs)
    table = Table(
        name="claw_metrics", title="Claw: valid grabs, toy coverage and Wasserstein distance to the true p(a|o)",
        label_columns=("Method", "Architecture"), columns=(*COLUMNS, Column("runs", "Runs", None, 0)),
        notes=[("Valid grabs: share of sampled actions inside a toy. Toys covered: share of an image's toys that "
               "receive at least 5% of its samples. Wasserstein: exact EMD (POT, Euclidean cost) between the "
               "model's samples and as many samples of the true p(a|o). Each metric is averaged over the 7 "
               "images, then over seeds.")],
    )
    for key in sorted(groups, key=lambda k: _cell_order(ctx, k)):
        rs = groups[key]
        row = {c.key: Cell.of([r.metrics.get(c.key, np.nan) for r in rs]) for c in COLUMNS}
        row["runs"] = Cell(text=str(len(rs)))
        table.rows.append(Row(_label(key), row))
    per_image = Table(
        name="claw_valid_per_image", title="Claw: valid-grab share and toy coverage per image",
        label_columns=("Method", "Architecture"),
        columns=tuple(Column(f"img{i}/{m}", f"{i} {'valid' if m == 'valid_share' else 'cov'}", "higher", 2)
                      for i in range(7) for m in ("valid_share", "mode_coverage")),
    )
    for key in sorted(groups, key=lambda k: _cell_order(ctx, k)):
        rs = groups[key]
        per_image.rows.append(Row(_label(key), {c.key: Cell.of([r.metrics.get(c.key, np.nan) for r in rs])
                                                 for c in per_image.columns}))
    return [write_table(ctx, table, ctx.runs), write_table(ctx, per_image, ctx.runs)]


@builder("claw_methods")
def claw_methods(ctx: Context) -> list[Item]:
    """For each image: the true distribution, then each cell's samples (its first seed)."""
    import matplotlib.pyplot as plt

    groups = cells(ctx.runs)
    keys = sorted(groups, key=lambda k: _cell_order(ctx, k))
    shown = [groups[k][0] for k in keys]
    data = [np.load(ctx.artifact(r, "claw_samples.npz")) for r in shown]
    if not data:
        return []
    images, true = data[0]["images"], data[0]["true"]
    n_img, n_col = len(images), 1 + len(shown)
    fig, axes = plt.subplots(n_img, n_col, figsize=(1.7 * n_col, 1.7 * n_img), squeeze=False)
    titles = ["true p(a|o)"] + [f"{m}\n{a}" for (m, a, _s) in keys]
    for i in range(n_img):
        img = images[i].transpose(1, 2, 0)
        for j in range(n_col):
            ax = axes[i, j]
            ax.imshow(img, extent=(0, 1, 0, 1), interpolation="nearest", alpha=0.85)
            pts = true[i] if j == 0 else data[j - 1]["samples"][i]
            if len(np.unique(pts.round(4), axis=0)) < 10:  # a point estimate: make the few points visible
                ax.scatter(pts[:, 0], pts[:, 1], s=40, c="crimson", marker="x", linewidths=1.5)
            else:
                ax.scatter(pts[:, 0], pts[:, 1], s=2.5, c="k", alpha=0.4, linewidths=0)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(titles[j], fontsize=8)
    fig.suptitle(f"Claw: samples of each method (seed 0, budget {ctx.budget})", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "claw_methods")
    plt.close(fig)
    return [Item("Claw: the methods figure (true p(a|o), then each method's samples)", files, ctx.suite.name,
                 ctx.budget, datasets_of(shown), [r.run_id for r in shown])]

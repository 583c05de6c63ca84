"""Claw reports: the metrics tables and the paper's claw figures.

Every figure shows, per image, the samples of one run per grid cell (its first seed).
"""

from __future__ import annotations

import numpy as np

from harness.registry import REPORTS
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import Key, cell_order, cells, find_cell, method_label, metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table

COLUMNS = (
    Column("valid_share", "Valid grabs", "higher"),
    Column("mode_coverage", "Toys covered", "higher"),
    Column("wasserstein", "Wasserstein to p(a|o)", "lower"),
)


def _label(key: Key) -> tuple[str, str]:
    return (method_label(key), key[1])


@REPORTS.register("claw_metrics")
def claw_metrics(ctx: Context) -> list[Item]:
    """The claw metrics table (valid grabs, toys covered, Wasserstein) and the per-image table."""
    groups = cells(ctx.runs)
    keys = sorted(groups, key=lambda k: cell_order(ctx, k))
    table = Table(
        name="claw_metrics",
        title="Claw: valid grabs, toy coverage and Wasserstein distance to the true p(a|o)",
        label_columns=("Method", "Architecture"), columns=(*COLUMNS, Column("runs", "Runs", None, 0)),
        notes=[("Valid grabs: share of sampled actions inside a toy. Toys covered: share of an image's "
                "toys that receive at least 5% of its samples. Wasserstein: exact EMD (POT, Euclidean cost) "
                "between the model's samples and as many samples of the true p(a|o). Each metric is averaged "
                "over the 7 images, then over seeds."), *overrides_note(ctx, ctx.runs)],
    )
    for key in keys:
        rs = groups[key]
        row = {c.key: metric_cell(rs, c.key, ctx) for c in COLUMNS}
        row["runs"] = Cell(text=str(len(rs)))
        table.rows.append(Row(_label(key), row))
    per_image = Table(
        name="claw_valid_per_image", title="Claw: valid-grab share and toy coverage per image",
        label_columns=("Method", "Architecture"),
        columns=tuple(Column(f"img{i}/{m}", f"{i} {'valid' if m == 'valid_share' else 'cov'}", "higher", 2)
                      for i in range(7) for m in ("valid_share", "mode_coverage")),
    )
    for key in keys:
        rs = groups[key]
        per_image.rows.append(Row(_label(key),
                                  {c.key: metric_cell(rs, c.key, ctx) for c in per_image.columns}))
    return [write_table(ctx, table, ctx.runs), write_table(ctx, per_image, ctx.runs)]


def sample_figure(ctx: Context, name: str, title: str, wanted: list[tuple[str, str, dict]],
                  images: list[int] | None = None) -> list[Item]:
    """Rows: images; columns: the true p(a|o), then each wanted (label, method, sampler) on mlp_sieve."""
    plt = pyplot()
    groups = cells(ctx.runs)
    cols = []
    for label, method, sampler in wanted:
        key = find_cell(groups, method, "mlp_sieve", **sampler)
        if key is not None:
            cols.append((label, groups[key][0]))
    if not cols:
        return []
    data = [np.load(ctx.artifact(r, "claw_samples.npz")) for _, r in cols]
    imgs, true = data[0]["images"], data[0]["true"]
    rows = images if images is not None else list(range(len(imgs)))
    n_col = 1 + len(cols)
    fig, axes = plt.subplots(len(rows), n_col, figsize=(1.6 * n_col, 1.6 * len(rows) + 0.4), squeeze=False)
    for i, img_i in enumerate(rows):
        for j in range(n_col):
            ax = axes[i, j]
            ax.imshow(imgs[img_i].transpose(1, 2, 0), extent=(0, 1, 0, 1), interpolation="nearest",
                      alpha=0.85)
            pts = true[img_i] if j == 0 else data[j - 1]["samples"][img_i]
            if len(np.unique(pts.round(4), axis=0)) < 10:  # a point estimate: make the few points visible
                ax.scatter(pts[:, 0], pts[:, 1], s=40, c="crimson", marker="x", linewidths=1.5)
            else:
                ax.scatter(pts[:, 0], pts[:, 1], s=2.5, c="k", alpha=0.4, linewidths=0)
            ax.set(xlim=(0, 1), ylim=(0, 1), xticks=[], yticks=[])
            if i == 0:
                ax.set_title("true p(a|o)" if j == 0 else cols[j - 1][0], fontsize=8)
    fig.suptitle(f"{title} (mlp_sieve, seed 0, budget {ctx.budget})", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / name)
    return [figure_item(ctx, title, files, [r for _, r in cols])]


@REPORTS.register("claw_methods")
def claw_methods(ctx: Context) -> list[Item]:
    """Figure: samples of the paper's modelling choices for BC on four claw images."""
    wanted = [("MSE", "mse", {}), ("mean-variance", "mean_var", {}), ("discretised", "discretised", {}),
              ("K-Means", "kmeans", {}), ("K-Means+residual", "kmeans_residual", {}),
              ("Diffusion BC", "diffusion_bc", {})]
    return sample_figure(ctx, "claw_methods", "Claw: modelling choices for BC", wanted, images=[1, 2, 4, 6])


@REPORTS.register("claw_full")
def claw_full(ctx: Context) -> list[Item]:
    """Figure: samples of every method on every claw image."""
    wanted = [("MSE", "mse", {}), ("mean-var", "mean_var", {}), ("discretised", "discretised", {}),
              ("K-Means", "kmeans", {}), ("K-Means+res.", "kmeans_residual", {}),
              ("EBM DFO", "ebm_dfo", {}), ("EBM Langevin", "ebm_langevin", {}),
              ("Diffusion BC", "diffusion_bc", {}), ("Diffusion-X", "diffusion_x", {"M": 8}),
              ("Diffusion-KDE", "diffusion_kde", {})]
    return sample_figure(ctx, "claw_full", "Claw: full comparison of every method", wanted)


@REPORTS.register("claw_sampling")
def claw_sampling(ctx: Context) -> list[Item]:
    """Figure: the sampling schemes of one diffusion model (M = 0, 8, 32, KDE, DDIM), and flow matching."""
    wanted = [("M=0 (Diffusion BC)", "diffusion_bc", {}), ("M=8", "diffusion_x", {"M": 8}),
              ("M=32", "diffusion_x", {"M": 32}), ("KDE", "diffusion_kde", {}),
              ("DDIM, 10 steps", "diffusion_bc", {"scheme": "ddim", "steps": 10}),
              ("flow matching, 10 steps", "flow_matching", {"steps": 10})]
    return sample_figure(ctx, "claw_sampling", "Claw: sampling schemes of one diffusion model", wanted)


@REPORTS.register("claw_cfg")
def claw_cfg(ctx: Context) -> list[Item]:
    """Figure: classifier-free guidance weight sweep on the claw."""
    from envs.claw.suite import (
        CFG_WEIGHTS,  # here, not at the top: registering the suite looks up these reports
    )

    wanted = [(f"w={w:g}", "diffusion_cfg", {"w": w}) for w in CFG_WEIGHTS]
    return sample_figure(ctx, "claw_cfg", "Claw: classifier-free guidance weight sweep", wanted)


@REPORTS.register("claw_energy")
def claw_energy(ctx: Context) -> list[Item]:
    """The learnt energy over the action square, per image, for each energy-based method."""
    plt = pyplot()
    groups = cells(ctx.runs)
    rows = [(label, groups[k][0]) for label, m in (("EBM DFO", "ebm_dfo"), ("EBM Langevin", "ebm_langevin"))
            if (k := find_cell(groups, m, "mlp_sieve")) is not None]
    rows = [(label, r, np.load(ctx.artifact(r, "claw_samples.npz"))) for label, r in rows]
    rows = [(label, r, d) for label, r, d in rows if "energy" in d]
    if not rows:
        return []
    n_img = rows[0][2]["energy"].shape[0]
    fig, axes = plt.subplots(2 * len(rows), n_img, figsize=(1.6 * n_img, 3.3 * len(rows)), squeeze=False)
    for i, (label, _r, d) in enumerate(rows):
        for j in range(n_img):
            ax_img, ax_e = axes[2 * i, j], axes[2 * i + 1, j]
            ax_img.imshow(d["images"][j].transpose(1, 2, 0), extent=(0, 1, 0, 1), interpolation="nearest")
            # low energy = likely: show -E so that likely actions are bright
            ax_e.imshow(-d["energy"][j], extent=(0, 1, 0, 1), origin="lower", cmap="magma")
            for ax in (ax_img, ax_e):
                ax.set(xticks=[], yticks=[])
            if j == 0:
                ax_e.set_ylabel(f"{label}\n-energy", fontsize=8)
    fig.suptitle("Claw: energy landscapes of the implicit-BC models (mlp_sieve, seed 0, budget "
                 f"{ctx.budget})",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "claw_energy")
    return [figure_item(ctx, "Claw: EBM energy landscapes", files, [r for _, r, _ in rows])]

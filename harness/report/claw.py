"""Claw reports: the metrics tables and the paper's claw figures.

Every figure shows, per image, the samples of one run per grid cell (its first seed).
"""

from __future__ import annotations

import json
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
Key = tuple[str, str, str]  # method, arch, sampler options as JSON


def cells(runs: list[RunRecord]) -> dict[Key, list[RunRecord]]:
    """Runs grouped by grid cell (method, architecture, sampler), seeds in order."""
    out: dict[Key, list[RunRecord]] = defaultdict(list)
    for r in sorted(runs, key=lambda r: int(r.tags.get("seed", 0))):
        out[(r.tags["method"], r.tags["arch"], r.tags.get("sampler", "{}"))].append(r)
    return out


def _order(ctx: Context, key: Key) -> tuple[int, int, str]:
    methods, archs = ctx.suite.methods(), ctx.suite.archs()
    m, a, s = key
    return (methods.index(m) if m in methods else 99, archs.index(a) if a in archs else 99, s)


def sampler_label(sampler: str) -> str:
    opts = json.loads(sampler or "{}")
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in opts.items())


def _label(key: Key) -> tuple[str, str]:
    m, a, s = key
    extra = sampler_label(s)
    return (f"{m} ({extra})" if extra else m, a)


def _overrides_note(ctx: Context, runs: list[RunRecord]) -> list[str]:
    """What some cells ran with beyond the suite's budget and the method's defaults."""
    import dataclasses

    from harness.registry import METHODS

    base = {f"budget.{k}": str(v) for k, v in vars(ctx.suite.budget(ctx.budget)).items()}
    notes = []
    seen = set()
    for key, rs in sorted(cells(runs).items(), key=lambda kv: _order(ctx, kv[0])):
        defaults = {f"method_config.{f.name}": str(f.default) for f in dataclasses.fields(METHODS.get(key[0]).Config)}
        diff = {k: v for k, v in rs[0].params.items() if (k in base and base[k] != v)
                or (k in defaults and defaults[k] != v)}
        text = ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in sorted(diff.items()))
        if diff and (key[0], text) not in seen:
            seen.add((key[0], text))
            notes.append(f"{key[0]} ran with {text}.")
    return notes


@builder("claw_metrics")
def claw_metrics(ctx: Context) -> list[Item]:
    groups = cells(ctx.runs)
    keys = sorted(groups, key=lambda k: _order(ctx, k))
    table = Table(
        name="claw_metrics", title="Claw: valid grabs, toy coverage and Wasserstein distance to the true p(a|o)",
        label_columns=("Method", "Architecture"), columns=(*COLUMNS, Column("runs", "Runs", None, 0)),
        notes=[("Valid grabs: share of sampled actions inside a toy. Toys covered: share of an image's toys that "
                "receive at least 5% of its samples. Wasserstein: exact EMD (POT, Euclidean cost) between the "
                "model's samples and as many samples of the true p(a|o). Each metric is averaged over the 7 "
                "images, then over seeds."), *_overrides_note(ctx, ctx.runs)],
    )
    for key in keys:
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
    for key in keys:
        rs = groups[key]
        per_image.rows.append(Row(_label(key), {c.key: Cell.of([r.metrics.get(c.key, np.nan) for r in rs])
                                                 for c in per_image.columns}))
    return [write_table(ctx, table, ctx.runs), write_table(ctx, per_image, ctx.runs)]


def _find(groups: dict[Key, list[RunRecord]], method: str, arch: str, **sampler: float) -> Key | None:
    for key in groups:
        m, a, s = key
        if m == method and a == arch and json.loads(s or "{}") == sampler:
            return key
    return None


def sample_figure(ctx: Context, name: str, title: str, wanted: list[tuple[str, str, dict]],
                  images: list[int] | None = None) -> list[Item]:
    """Rows: images; columns: the true p(a|o), then each wanted (label, method, sampler) on mlp_sieve."""
    import matplotlib.pyplot as plt

    groups = cells(ctx.runs)
    cols = []
    for label, method, sampler in wanted:
        key = _find(groups, method, "mlp_sieve", **sampler)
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
            ax.imshow(imgs[img_i].transpose(1, 2, 0), extent=(0, 1, 0, 1), interpolation="nearest", alpha=0.85)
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
    plt.close(fig)
    runs = [r for _, r in cols]
    return [Item(title, files, ctx.suite.name, ctx.budget, datasets_of(runs), [r.run_id for r in runs])]


@builder("claw_methods")
def claw_methods(ctx: Context) -> list[Item]:
    wanted = [("MSE", "mse", {}), ("mean-variance", "mean_var", {}), ("discretised", "discretised", {}),
              ("K-Means", "kmeans", {}), ("K-Means+residual", "kmeans_residual", {}),
              ("Diffusion BC", "diffusion_bc", {})]
    return sample_figure(ctx, "claw_methods", "Claw: modelling choices for BC", wanted, images=[1, 2, 4, 6])


@builder("claw_full")
def claw_full(ctx: Context) -> list[Item]:
    wanted = [("MSE", "mse", {}), ("mean-var", "mean_var", {}), ("discretised", "discretised", {}),
              ("K-Means", "kmeans", {}), ("K-Means+res.", "kmeans_residual", {}),
              ("EBM DFO", "ebm_dfo", {}), ("EBM Langevin", "ebm_langevin", {}),
              ("Diffusion BC", "diffusion_bc", {}), ("Diffusion-X", "diffusion_x", {"M": 8}),
              ("Diffusion-KDE", "diffusion_kde", {})]
    return sample_figure(ctx, "claw_full", "Claw: full comparison of every method", wanted)


@builder("claw_sampling")
def claw_sampling(ctx: Context) -> list[Item]:
    wanted = [("M=0 (Diffusion BC)", "diffusion_bc", {}), ("M=8", "diffusion_x", {"M": 8}),
              ("M=32", "diffusion_x", {"M": 32}), ("KDE", "diffusion_kde", {})]
    return sample_figure(ctx, "claw_sampling", "Claw: sampling schemes of one diffusion model", wanted)


@builder("claw_cfg")
def claw_cfg(ctx: Context) -> list[Item]:
    from harness.suites.claw import CFG_WEIGHTS

    wanted = [(f"w={w:g}", "diffusion_cfg", {"w": w}) for w in CFG_WEIGHTS]
    return sample_figure(ctx, "claw_cfg", "Claw: classifier-free guidance weight sweep", wanted)


@builder("claw_energy")
def claw_energy(ctx: Context) -> list[Item]:
    """The learnt energy over the action square, per image, for each energy-based method."""
    import matplotlib.pyplot as plt

    groups = cells(ctx.runs)
    rows = [(label, groups[k][0]) for label, m in (("EBM DFO", "ebm_dfo"), ("EBM Langevin", "ebm_langevin"))
            if (k := _find(groups, m, "mlp_sieve")) is not None]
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
    fig.suptitle(f"Claw: energy landscapes of the implicit-BC models (mlp_sieve, seed 0, budget {ctx.budget})",
                 fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "claw_energy")
    plt.close(fig)
    return [Item("Claw: EBM energy landscapes", files, ctx.suite.name, ctx.budget,
                 datasets_of([r for _, r, _ in rows]), [r.run_id for _, r, _ in rows])]

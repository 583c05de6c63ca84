"""Kitchen reports: the paper's robotic-control tables and figures, and the dataset card.

Tables (Markdown + LaTeX): the main table grouped by architecture (Tasks>=4, Tasks / Time /
State Wasserstein, Density, Coverage), the task-completion table (Tasks>=1..5), the time
Wasserstein per number of tasks, the guidance table (suite ``kitchen-cfg``) and, for each, a
"paper vs this run" table. Figures (PNG + PDF): time to complete 1..4 tasks, and a scatter
matrix of the 9 action dimensions sampled from diffusion_bc along one rollout.

The reference rows come from the demonstration set the runs trained on: "demonstrations" (all of
them) and "demonstrations sub-sampled" (100 drawn without replacement, 5 draws, scored like a
method: envs/kitchen/scoring.py). They, the dataset card and the time figure's demonstrations are
read as the set's facts (:func:`kitchen_facts`, ``harness.report.carried``): computed from the local
cache where the set is there with the runs' fingerprint, else those the export carries.

Runs trained on a set made by a generator whose bytes depend on the CPU (``CPU_DEPENDENT_GENERATORS``)
are labelled under every kitchen table and at the top of the page, with their precision.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from envs.kitchen import dataset as kd
from envs.kitchen.scoring import (
    SUBSAMPLE_DEMOS,
    demo_completions,
    reference,
    subsample_scores,
    task_metrics,
)
from harness.registry import REPORTS
from harness.report.carried import COMPUTED, Facts, carries, labels
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import Key, cell_order, cells, method_label, metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table
from harness.rescore import SUBSAMPLE
from harness.tracking import RunRecord

PAPER_DIR = Path(__file__).parent / "paper"

MAIN = (
    Column("tasks_ge_4", "Tasks>=4", "higher", 2),
    Column("tasks_wasserstein", "Tasks W", "lower", 2),
    Column("tasks_wasserstein_counts", "Tasks W (counts)", None, 2),  # shown, not ranked: a reconstruction
    Column("time_wasserstein", "Time W", "lower", 2),
    Column("state_wasserstein", "State W", "lower", 3),
    Column("density", "Density", "higher", 2),
    Column("coverage", "Coverage", "higher", 2),
)
TASKS_COLS = (Column("tasks_mean", "Tasks", "higher", 2),
              *(Column(f"tasks_ge_{k}", f"Tasks>={k}", "higher", 2) for k in range(1, 6)))
TIME_COLS = (*(Column(f"time_wasserstein/{k}", f"{k} task{'s' if k > 1 else ''}", "lower", 2) for k in range(1, 5)),
             Column("time_wasserstein", "Mean", "lower", 2))
CFG_FIRST = ("microwave", "kettle", "bottom burner")
RUNS = Column("runs", "Runs", None, 0)

DEFINITIONS = (
    "Each run: 100 rollouts of 280 steps from fixed reset seeds (rollout i: seed 1000000 + i); a task counts once, "
    "when its object is within 0.3 (L2) of its goal. Tasks W: exact EMD between the distributions of completed task "
    "sequences of rollouts and demonstrations, ground metric the Levenshtein edit distance between sequences (ours; "
    "the paper does not state one). Tasks W (counts): our reconstruction of the paper's, scipy's 1-D Wasserstein "
    "between the vectors of per-sequence counts (4-task sequences; demonstrations scaled to 100 rollouts) taken as "
    "samples (harness/metrics/tasks.py; it matches 14 of the paper's 16 published values from their Tasks>=4, not "
    "K-Means's 5.25); the paper-vs-run table compares the paper's Tasks W with both. Time W: per N = 1..4, 1-D Wasserstein between the step at which the N-th task "
    "completed (rollouts and demonstrations that completed N), then their mean; blank where a method never completed "
    "N tasks. State W: EMD (Euclidean) between rollout states (28,000) and every demonstration state; which protocol "
    "each run used (exact at the full size, or the mean of 5 exact EMDs between fixed-seed subsamples of 2000 "
    "states per side, biased upwards) is said under the table. "
    "Density, Coverage: Naeem et al. (2020), k = 10, real = every demonstration state, fake = the rollout states."
)

TASKS_NOTE = ("Tasks: mean number of tasks completed per rollout; Tasks>=N: share of rollouts that completed at "
              "least N of the 7 tasks (the demonstrations do 4).")
TIME_NOTE = ("Per N: 1-D Wasserstein (in env steps) between the step at which the N-th task completed in rollouts "
             "and in demonstrations; blank where no rollout of a run completed N tasks (a cell averages the runs "
             "where it is defined).")
CFG_NOTE = ("diffusion_cfg on the MLP sieve, trained with observation dropout 0.1 (one model per seed, sampled at "
            "every w). First-task columns: share of rollouts (%) whose first completed task is each; other or none: "
            "another task first, or no task.")


#: generator versions of the kitchen demonstrator whose demonstrations depend on the CPU that builds them (issue
#: 30: the BLAS kernel and the libm variant a CPU gets reach the data; kitchen-demo-2 gave 7965699281b6 on the
#: Intel Xeon machines, f6a4e59c50d9 on AMD EPYC): runs trained on their sets are labelled until trained again
CPU_DEPENDENT_GENERATORS = ("kitchen-demo-2",)
#: the columns whose sub-sampled reference cells the facts keep
REFERENCE_KEYS = tuple(dict.fromkeys(c.key for c in (*MAIN, *TASKS_COLS, *TIME_COLS)))


# --- data -------------------------------------------------------------------------------------
def _prints(runs: Sequence[RunRecord]) -> dict[str, frozenset[str]]:
    """The fingerprints the runs recorded, per dataset name (a run on a fixed-seed subset, smoke, records
    "<fingerprint>:<size>")."""
    names = sorted({r.tags.get("dataset", "") for r in runs} - {""})
    return {name: frozenset(r.tags.get("dataset_fingerprint", "").split(":")[0] for r in runs
                            if r.tags.get("dataset") == name) for name in names}


def _dataset(ctx: Context) -> kd.KitchenData | None:
    """The demonstration set the runs trained on, from the local cache (None when it is not here);
    loaded and verified once per report."""
    prints = _prints(ctx.runs)
    return ctx.once(("kitchen-dataset", tuple(sorted(prints.items()))), lambda: _load_dataset(prints))


def _load_dataset(prints: dict[str, frozenset[str]]) -> kd.KitchenData | None:
    for name, fps in prints.items():
        try:
            data = kd.load(kd.data_dir() / name)
        except kd.DatasetError:
            continue
        if fps <= {data.fingerprint}:  # a set rebuilt since the runs is not their reference
            return data
    return None


def kitchen_facts(data: kd.KitchenData, protocols: Sequence[str], files: Path) -> Facts:
    """What the kitchen's tables and figures read from a dataset: its manifest, its size, the task metrics of
    every demonstration, their completion steps, the reference row's sub-sampled cells for each State W
    ``protocols`` (:func:`subsampled`), and its card (written under ``files``)."""
    card = kd.write_card(data, files / f"{data.name}-{data.fingerprint}")
    stem = card.name.removesuffix(".md")
    names = [f"{stem}.png", card.name, f"{stem}.pdf"]  # the index shows the first
    manifest = {k: v for k, v in data.manifest.items() if k != "failed_at"}
    return Facts(data.name, data.fingerprint, {
        "manifest": manifest, "demos": len(data.lengths),
        "cpu_dependent": manifest.get("generator") in CPU_DEPENDENT_GENERATORS,
        "demonstrations": task_metrics(demo_completions(data, np.arange(len(data.lengths)))),
        "completion_steps": reference(data).steps,
        "subsampled": {p: subsampled(data, p) for p in protocols}, "card": names},
        files={n: card.parent / n for n in names})


def subsampled(data: kd.KitchenData, protocol: str) -> dict:
    """The "demonstrations sub-sampled" reference row under a State W protocol: per column, the mean, standard
    error and count of its draws' values (``Cell.of``), with the number of draws and of demonstrations each."""
    subs = subsample_scores(data, protocol=protocol)
    cells = {k: Cell.of([s.get(k, math.nan) for s in subs]) for k in REFERENCE_KEYS}
    return {"draws": len(subs), "demos": min(SUBSAMPLE_DEMOS, len(data.lengths)),
            "cells": {k: [c.mean, c.se, c.n] for k, c in cells.items()}}


def export_facts(runs: Sequence[RunRecord], scratch: Path) -> list[Facts]:
    """``harness export``: the facts of the runs' dataset where it is on this machine with their fingerprint,
    with the reference row under the State W protocol their tables show."""
    data = _load_dataset(_prints(runs))
    return [] if data is None else [kitchen_facts(data, (state_w_note(runs)[0],), scratch)]


def _facts(ctx: Context) -> Facts | None:
    """The facts of the runs' dataset: computed from the local cache where the set is there with the runs'
    fingerprint, else those of the export the runs were read from; None when neither has them (once per
    report)."""
    prints = _prints(ctx.runs)

    def find() -> Facts | None:
        data = _dataset(ctx)
        if data is not None:
            return kitchen_facts(data, (), ctx.scratch / "kitchen-facts")
        keys = [f"{name}-{next(iter(fps))}" for name, fps in prints.items() if len(fps) == 1]
        return next((ctx.carried[k] for k in keys if k in ctx.carried), None)

    return ctx.once(("kitchen-facts", tuple(sorted(prints.items()))), find)


def _subsampled(ctx: Context, facts: Facts, protocol: str) -> dict | None:
    """The sub-sampled reference row under ``protocol``: the facts' (an export's) or computed from the local set."""
    if protocol in facts.values.get("subsampled", {}):
        return facts.values["subsampled"][protocol]
    data = _dataset(ctx)
    if data is None or data.fingerprint != facts.fingerprint:
        return None
    return ctx.once(("kitchen-subsampled", data.fingerprint, protocol), lambda: subsampled(data, protocol))


def _labels(ctx: Context, runs: Sequence[RunRecord]) -> list[str]:
    """The label of runs trained on CPU-dependent demonstrations (``harness.report.carried.labels``), also said
    at the top of the page."""
    facts = _facts(ctx)
    lines = labels(runs, {facts.key: facts} if facts else {})
    for line in lines:
        ctx.notice(line)
    return lines


def _label(key: Key) -> tuple[str, str]:
    return (key[1], method_label(key))


def _ordered(ctx: Context) -> list[tuple[Key, list[RunRecord]]]:
    """Grid cells grouped by architecture (the paper's order), then method."""
    from methods.nets import ARCHS  # here: registering the suites loads this module, which needs no torch

    groups = cells(ctx.runs)

    def order(k: Key) -> tuple:
        m, _, s = cell_order(ctx, k)
        return (ARCHS.index(k[1]) if k[1] in ARCHS else len(ARCHS), m, s)

    return [(k, groups[k]) for k in sorted(groups, key=order)]


def state_w_note(runs: Sequence[RunRecord]) -> tuple[str, str]:
    """The state-Wasserstein protocol the runs used ("exact" when every run's value is, else "subsample") and
    the note saying so."""
    exact = [r for r in runs if r.metrics.get("state_wasserstein_exact") == 1.0]
    if runs and len(exact) == len(runs):
        gap = max(r.metrics.get("state_wasserstein_gap", 0.0) for r in exact)
        rescored = sum("rescored" in r.tags for r in exact)
        return "exact", (f"State W is exact at the full size for every run (certified to within {gap:.1e}: "
                         "column generation, harness/metrics/transport.py)"
                         + (f"; {rescored} runs rescored from their stored rollouts (`harness rescore`)."
                            if rescored else "."))
    exact_ids = {r.run_id for r in exact}
    shown = [r for r in runs if r.run_id not in exact_ids]
    held = sum("rescored" in r.tags for r in shown)
    born = sum("rescored" not in r.tags and f"state_wasserstein{SUBSAMPLE}" in r.metrics for r in shown)
    already = [f"{held} {'is' if held == 1 else 'are'} rescored already"] if held else []
    already += [f"{born} {'was' if born == 1 else 'were'} scored exactly at birth"] if born else []
    return "subsample", (f"State W follows the subsample protocol for {len(runs) - len(exact)} of {len(runs)} runs "
                         "(5 exact EMDs between 2000-state subsamples, biased upwards); `harness rescore` makes "
                         "them exact from their stored rollouts, and `HARNESS_STATE_W=exact harness run --rerun` "
                         "one imported from an export, which has none"
                         + (f" ({' and '.join(already)}: {'its' if held + born == 1 else 'their'} values by the "
                            "subsample protocol are shown until every run is exact)." if already else "."))


def _reference_rows(ctx: Context, columns: Sequence[Column]) -> tuple[list[Row], list[str]]:
    """The demonstrations' rows (all; sub-sampled) for ``columns``, and a note on where they come from."""
    facts = _facts(ctx)
    protocol, _ = state_w_note(ctx.runs)
    sub = _subsampled(ctx, facts, protocol) if facts is not None else None
    if facts is None or sub is None:
        return [], ["Reference rows left out: the runs' demonstration set is not in the local data cache"
                    + (", nor in the export the runs come from." if ctx.carried else ".")]
    full = facts.values["demonstrations"]
    rows = [Row(("dataset", "demonstrations"), {c.key: Cell.of([full[c.key]]) for c in columns if c.key in full}
                | {"runs": Cell(text="")}, ranked=False)]
    cells = sub["cells"]
    rows.append(Row(("dataset", "demonstrations sub-sampled"),
                    {c.key: Cell(cells[c.key][0], cells[c.key][1], int(cells[c.key][2])) for c in columns
                     if c.key in cells} | {"runs": Cell(text=f"{sub['draws']} draws")}, ranked=False))
    note = (f"Reference rows: all {facts.values['demos']} demonstrations of {facts.name} ({facts.fingerprint}), "
            f"and {sub['demos']} of them drawn without replacement ({sub['draws']} fixed-seed draws, mean ± SE over "
            "draws) scored like a method's rollouts against all of them "
            f"(State W: {protocol}).")
    if facts.source != COMPUTED:
        note += f" These rows and the dataset card: {facts.source}."
    return rows, [note]


def _metric_table(ctx: Context, name: str, title: str, columns: Sequence[Column], notes: list[str],
                  reference: bool = True) -> tuple[Table, list[tuple[Key, list[RunRecord]]]]:
    ordered = _ordered(ctx)
    sw_note = [state_w_note(ctx.runs)[1]] if any(c.key == "state_wasserstein" for c in columns) else []
    table = Table(name=name, title=title, label_columns=("Architecture", "Method"), columns=(*columns, RUNS),
                  notes=[*_labels(ctx, ctx.runs), *notes, *sw_note, *overrides_note(ctx, ctx.runs)])
    for key, rs in ordered:
        table.rows.append(Row(_label(key), {c.key: metric_cell(rs, c.key, ctx) for c in columns}
                              | {"runs": Cell(text=str(len(rs)))}))
    if reference:
        rows, ref_notes = _reference_rows(ctx, columns)
        table.rows.extend(rows)
        table.notes.extend(ref_notes)
    return table, ordered


# --- tables -----------------------------------------------------------------------------------
@REPORTS.register("kitchen_main")
@carries(export_facts)
def kitchen_main(ctx: Context) -> list[Item]:
    """The kitchen main table (Tasks>=4, Tasks / Time / State W, density, coverage) and the dataset card."""
    if not ctx.runs:
        return []
    table, _ = _metric_table(ctx, "kitchen_main", "Kitchen: tasks, and Wasserstein, density and coverage against "
                             "the demonstrations", MAIN, [DEFINITIONS])
    items = [write_table(ctx, table, ctx.runs)]
    card = _dataset_card(ctx)
    if card:
        items.append(card)
    return items


@REPORTS.register("kitchen_tasks")
@carries(export_facts)
def kitchen_tasks(ctx: Context) -> list[Item]:
    """Table: tasks completed per rollout, Tasks>=1..5."""
    if not ctx.runs:
        return []
    table, _ = _metric_table(ctx, "kitchen_tasks", "Kitchen: tasks completed per rollout", TASKS_COLS,
                             [TASKS_NOTE])
    return [write_table(ctx, table, ctx.runs)]


@REPORTS.register("kitchen_time")
def kitchen_time(ctx: Context) -> list[Item]:
    """Table: time Wasserstein per number of tasks."""
    if not ctx.runs:
        return []
    table, _ = _metric_table(ctx, "kitchen_time_wasserstein", "Kitchen: time Wasserstein per number of tasks",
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
    table = Table(name="kitchen_cfg", title="Kitchen: classifier-free guidance, Tasks>=4 and the first task completed",
                  label_columns=("Guidance w",), columns=cols,
                  notes=[*_labels(ctx, ctx.runs), CFG_NOTE, *overrides_note(ctx, ctx.runs)])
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
    facts = _facts(ctx)
    full = facts.values["demonstrations"] if facts is not None else {}
    if "tasks_ge_4" in full and all(f"first/{t}" in full for t in CFG_FIRST):
        table.rows.append(Row(("demonstrations",), {"tasks_ge_4": Cell.of([full["tasks_ge_4"]]),
                                                    **{k: Cell.of([v]) for k, v in shares(full).items()},
                                                    "runs": Cell(text="")}, ranked=False))
    items = [write_table(ctx, table, ctx.runs)]
    paper = _paper_rows("kitchen_cfg.csv")
    cmp = Table(name="kitchen_cfg_paper", title="Kitchen guidance: the paper's values beside this run's",
                label_columns=("Guidance w", "Metric"), columns=PAPER_COLS, notes=[PAPER_NOTE])
    for row in table.rows:
        w = row.label[0]
        ref = next((p for p in paper if _same_w(p["guidance_w"], w)), None)
        for col, pkey in (("tasks_ge_4", "tasks_ge4"), ("first/microwave", "first_microwave_pct"),
                          ("first/kettle", "first_kettle_pct"), ("first/bottom burner", "first_bottom_burner_pct"),
                          ("first/other", "first_other_or_failure_pct")):
            title = next(c.title for c in cols if c.key == col)
            cmp.rows.append(_paper_row((w, title), row.cells.get(col, Cell()), _num(ref, pkey)))
    items.append(write_table(ctx, cmp, ctx.runs))
    return items


def _same_w(paper_w: str, w: str) -> bool:
    if w == "demonstrations":
        return paper_w == "human"
    try:
        return float(paper_w) == float(w)
    except ValueError:
        return False


# --- paper vs this run ------------------------------------------------------------------------
PAPER_COLS = (Column("paper", "Paper", None, 3), Column("run", "This run", None, 3),
              Column("diff", "This run - paper", None, 3))
PAPER_NOTE = ("Paper: the published value (Pearce et al., ICLR 2023; envs/kitchen/paper/, transcribed as reference "
              "data), obtained on 566 human demonstrations at the paper's budget. This run: this harness's runs, on "
              "the dataset and budget named below; the difference is not a test of the method at another budget.")
PAPER_MAIN = {"tasks_ge_4": "tasks_ge4", "tasks_wasserstein": "tasks_wasserstein",
              "tasks_wasserstein_counts": "tasks_wasserstein",
              "time_wasserstein": "time_wasserstein", "state_wasserstein": "state_wasserstein",
              "density": "density", "coverage": "coverage"}
PAPER_TASKS = {"tasks_mean": "tasks_completed", **{f"tasks_ge_{k}": f"tasks_ge{k}" for k in range(1, 6)}}
PAPER_TIME = {f"time_wasserstein/{k}": f"task{k}" for k in range(1, 5)}


@functools.cache
def _paper_rows(name: str) -> list[dict[str, str]]:
    with (PAPER_DIR / name).open() as f:
        return list(csv.DictReader(f))


def _num(row: dict[str, str] | None, key: str) -> float:
    if row is None or not row.get(key, ""):
        return math.nan
    return float(row[key])


def _paper_row(label: tuple[str, ...], run: Cell, paper: float) -> Row:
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
                notes=[*_labels(ctx, ctx.runs), PAPER_NOTE])
    ordered = _ordered(ctx)
    for key, rs in ordered:
        method, arch, _ = key
        for fname, (mapping, columns) in tables.items():
            ref = next((p for p in _paper_rows(fname) if p["architecture"] == arch and p["method"] == method), None)
            for col in columns:
                if col.key not in mapping or (fname != "kitchen_main.csv" and col.key in PAPER_MAIN):
                    continue  # each metric once: from the main table where it is there
                cmp.rows.append(_paper_row((*_label(key), col.title), metric_cell(rs, col.key, ctx), _num(ref, mapping[col.key])))
    return [write_table(ctx, cmp, ctx.runs)]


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
    facts = _facts(ctx)
    groups = cells(ctx.runs)
    wanted = [(k, groups[k]) for k in sorted(groups) if k[1] == "transformer" and k[0] in ("mse", "diffusion_x")]
    if facts is None or "completion_steps" not in facts.values or not wanted:
        return []
    demo = facts.values["completion_steps"]
    series = [(_label(k)[1], _completions(ctx, rs), rs) for k, rs in wanted]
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
    fig.suptitle(f"Kitchen: time to complete 1-4 tasks (transformer, all seeds, budget {ctx.budget})", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_time_to_complete")
    return [figure_item(ctx, "Kitchen: time to complete 1-4 tasks", files, [r for _, _, rs in series for r in rs])]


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
            and any(ctx.has_artifact(r, "model.pt") and ctx.has_artifact(r, "rollouts.npz") for r in groups[k])]
    if not keys:
        return []
    key = min(keys, key=lambda k: ({"mlp_sieve": 0, "transformer": 1}.get(k[1], 2), k))
    run = next(r for r in groups[key] if ctx.has_artifact(r, "model.pt") and ctx.has_artifact(r, "rollouts.npz"))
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
    handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=f"t={t}") for t, c in zip(ACTION_STEPS, colors,
                                                                                                 strict=True)]
    fig.legend(handles=handles, loc="upper right", fontsize=8)
    fig.suptitle(f"Kitchen: {N_ACTION_SAMPLES} diffusion_bc ({key[1]}, seed {run.tags.get('seed')}) action samples at "
                 f"six timesteps of rollout 0 (budget {ctx.budget})", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.93, 0.97))
    files = save_figure(fig, ctx.out_dir / "kitchen_action_samples", dpi=100)
    return [figure_item(ctx, "Kitchen: diffusion_bc action samples along a rollout", files, [run])]


CURVE_METRICS = (("tasks_mean", "tasks per rollout"), ("tasks_ge_4", "Tasks>=4"), ("train/loss", "training loss"),
                 ("val_loss", "validation loss (held-out demonstrations)"))
#: the curves drawn as lines on a log scale (logged often), not as evaluation points
LOSSES = ("train/loss", "val_loss")


@REPORTS.register("kitchen_learning_curves")
def kitchen_learning_curves(ctx: Context) -> list[Item]:
    """Figure: tasks per rollout, Tasks>=4, the training and validation losses against training samples, one line per
    cell (mean over seeds), the seeds' range as a band; from the runs' stepped metrics."""
    # each run's stepped metrics, read from the store once
    stepped = {r.run_id: {m: dict(ctx.tracker.curve(r.run_id, m)) for m, _ in CURVE_METRICS} for r in ctx.runs}
    groups = {k: rs for k, rs in _ordered(ctx) if any(stepped[r.run_id]["tasks_mean"] for r in rs)}
    if not groups:
        return []
    plt = pyplot()
    fig, axes = plt.subplots(1, len(CURVE_METRICS), figsize=(5 * len(CURVE_METRICS), 3.6))
    for (key, rs), color in zip(groups.items(), plt.cm.tab20(np.linspace(0, 1, max(len(groups), 2))), strict=False):
        for ax, (metric, _) in zip(axes, CURVE_METRICS, strict=True):
            curves = []
            for r in rs:  # the runs with a curve (a run logged without one is left out of the line)
                pts = dict(stepped[r.run_id][metric])
                if pts and metric in r.metrics and "train/samples" in r.metrics:  # the final evaluation closes it
                    pts[int(r.metrics["train/samples"])] = r.metrics[metric]
                if pts:
                    curves.append(pts)
            xs = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
            if not xs:
                continue
            ys = np.array([[c[x] for x in xs] for c in curves])
            ax.plot(xs, ys.mean(0), color=color, lw=1.4, marker=None if metric in LOSSES else "o", ms=3,
                    label=" ".join(_label(key)))
            ax.fill_between(xs, ys.min(0), ys.max(0), color=color, alpha=0.2, lw=0)
    for ax, (metric, title) in zip(axes, CURVE_METRICS, strict=True):
        ax.set(xscale="log", xlabel="training samples", title=title)
        if metric in LOSSES:
            ax.set_yscale("log")
    axes[0].legend(fontsize=6)
    fig.suptitle(f"Kitchen: learning curves (mean over seeds, band: their range; budget {ctx.budget})", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_learning_curves")
    return [figure_item(ctx, "Kitchen: learning curves", files, [r for rs in groups.values() for r in rs])]


def _dataset_card(ctx: Context) -> Item | None:
    """The card of the dataset the runs trained on, from its facts (the local cache's, or an export's)."""
    facts = _facts(ctx)
    if facts is None or not facts.values.get("card"):
        return None
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for name in facts.values["card"]:
        shutil.copyfile(facts.files[name], ctx.out_dir / name)
        files.append(ctx.out_dir / name)
    return Item(f"Kitchen dataset card: {facts.name}", files, ctx.suite.name, ctx.budget,
                [f"{facts.name} ({facts.fingerprint})"], [])


COST_COLS = (Column("sampling_ms", "ms per action", "lower", 2), Column("max_hz", "Max Hz", "higher", 0),
             Column("tasks_ge_4", "Tasks>=4", "higher", 2), Column("tasks_mean", "Tasks", "higher", 2),
             Column("state_wasserstein", "State W", "lower", 3),
             Column("tasks_ge_4_per_ms", "Tasks>=4 per ms", "higher", 4), RUNS)
COST_NOTE = ("ms per action: the median of the suite's timed calls at batch 1 (one observation of the held-out "
             "demonstrations, one action, after warm-up calls; the environment excluded), on the device and "
             "threads recorded with each run. Every diffusion row samples one trained model (`model_from_run` "
             "names the run that trained it). steps: denoising steps of a respaced schedule (Nichol & Dhariwal "
             "2021); DDIM: the deterministic sampler of the same model (Song et al. 2021); M: Diffusion-X's extra "
             "steps at tau = 1; kde_samples: Diffusion-KDE's candidates per action; flow: flow matching (its own "
             "model, trained here) with that many Euler steps.")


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
    timed = [(k, rs) for k, rs in _ordered(ctx) if all("sampling_ms" in r.metrics for r in rs)]
    if not timed:
        return []
    # within a method, its samplers from the cheapest to the costliest
    order = {m: i for i, m in enumerate(dict.fromkeys(k[0] for k, _ in timed))}
    groups = dict(sorted(timed, key=lambda kv: (order[kv[0][0]], float(np.mean([r.metrics["sampling_ms"]
                                                                                 for r in kv[1]])))))
    table = Table(name="kitchen_cost_quality", title="Kitchen: sampling cost against quality",
                  label_columns=("Architecture", "Method"), columns=COST_COLS,
                  notes=[*_labels(ctx, ctx.runs), COST_NOTE, state_w_note(ctx.runs)[1],
                         *overrides_note(ctx, ctx.runs)])
    for key, rs in groups.items():
        row = {c.key: metric_cell(rs, c.key, ctx) for c in COST_COLS[:-2]}  # the logged metrics; then derived, count
        row["tasks_ge_4_per_ms"] = Cell.of([r.metrics["tasks_ge_4"] / r.metrics["sampling_ms"] for r in rs])
        table.rows.append(Row(_label(key), row | {"runs": Cell(text=str(len(rs)))}))
    runs = [r for rs in groups.values() for r in rs]
    items = [write_table(ctx, table, runs)]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    colors = {"mse": "black", "diffusion_bc": "tab:blue", "diffusion_x": "tab:orange", "diffusion_kde": "tab:green",
              "flow_matching": "tab:purple"}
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
    fig.suptitle(f"Kitchen: what each sampler costs and buys (budget {ctx.budget}; mean over seeds)", fontsize=9)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "kitchen_cost_quality")
    items.append(figure_item(ctx, "Kitchen: sampling cost against quality", files, runs))
    return items


from envs.kitchen import report_ablation  # noqa: E402, F401  (the diffusion study's reports)

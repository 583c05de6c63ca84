"""What the kitchen's tables share: the dataset the runs trained on and its facts (reference rows, card,
demonstrations' completion steps), cell labels and order, the reference rows, the metric-table builder and the
labels of runs on CPU-dependent data.

The reference rows come from the demonstration set the runs trained on: "demonstrations" (all of them) and
"demonstrations sub-sampled" (100 drawn without replacement, 5 draws, scored like a method:
envs/kitchen/scoring.py). They, the dataset card and the time figure's demonstrations are read as the set's
facts (:func:`kitchen_facts`, ``harness.report.carried``): computed from the local cache where the set is
there with the runs' fingerprint, else those the export carries.

Runs trained on a set made by a generator whose bytes depend on the CPU (``CPU_DEPENDENT_GENERATORS``) are
labelled under every kitchen table and at the top of the page, with their precision.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from envs.kitchen import dataset as kd
from envs.kitchen.scoring import (
    EXACT_FLAG,
    SUBSAMPLE,
    SUBSAMPLE_DEMOS,
    demo_completions,
    reference,
    subsample_scores,
    task_metrics,
)
from harness.report.carried import COMPUTED, Facts, labels
from harness.report.context import Context, Item
from harness.report.grid import Key, cell_order, cells, method_label, metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord

PAPER_DIR = Path(__file__).resolve().parents[1] / "paper"  # envs/kitchen/paper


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


TIME_COLS = (*(Column(f"time_wasserstein/{k}", f"{k} task{'s' if k > 1 else ''}", "lower", 2)
               for k in range(1, 5)),
             Column("time_wasserstein", "Mean", "lower", 2))


CFG_FIRST = ("microwave", "kettle", "bottom burner")


RUNS = Column("runs", "Runs", None, 0)


DEFINITIONS = (
    "Each run: 100 rollouts of 280 steps from fixed reset seeds (rollout i: seed 1000000 + i); a task "
    "counts once, when its object is within 0.3 (L2) of its goal. Tasks W: exact EMD between the "
    "distributions of completed task sequences of rollouts and demonstrations, ground metric the Levenshtein "
    "edit distance between sequences (ours; the paper does not state one). Tasks W (counts): our "
    "reconstruction of the paper's, scipy's 1-D Wasserstein between the vectors of per-sequence counts "
    "(4-task sequences; demonstrations scaled to 100 rollouts) taken as samples (harness/metrics/tasks.py; "
    "it matches 14 of the paper's 16 published values from their Tasks>=4, not K-Means's 5.25); the "
    "paper-vs-run table compares the paper's Tasks W with both. Time W: per N = 1..4, 1-D Wasserstein "
    "between the step at which the N-th task completed (rollouts and demonstrations that completed N), then "
    "their mean; blank where a method never completed N tasks. State W: EMD (Euclidean) between rollout "
    "states (28,000) and every demonstration state; which protocol each run used (exact at the full size, or "
    "the mean of 5 exact EMDs between fixed-seed subsamples of 2000 states per side, biased upwards) is said "
    "under the table. Density, Coverage: Naeem et al. (2020), k = 10, real = every demonstration state, "
    "fake = the rollout states."
)


TASKS_NOTE = ("Tasks: mean number of tasks completed per rollout; Tasks>=N: share of rollouts that "
              "completed at least N of the 7 tasks (the demonstrations do 4).")


TIME_NOTE = ("Per N: 1-D Wasserstein (in env steps) between the step at which the N-th task completed in "
             "rollouts and in demonstrations; blank where no rollout of a run completed N tasks (a cell "
             "averages the runs where it is defined).")


CFG_NOTE = ("diffusion_cfg on the MLP sieve, trained with observation dropout 0.1 (one model per seed, "
            "sampled at every w). First-task columns: share of rollouts (%) whose first completed task is "
            "each; other or none: another task first, or no task.")


#: generator versions of the kitchen demonstrator whose demonstrations depend on the CPU that builds them
#: (issue 30: the BLAS kernel and the libm variant a CPU gets reach the data; kitchen-demo-2 gave 7965699281b6
#: on the Intel Xeon machines, f6a4e59c50d9 on AMD EPYC):
#: runs trained on their sets are labelled until trained again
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
    error and count of its draws' values (``Cell.of``), with the number of draws and of
    demonstrations each."""
    subs = subsample_scores(data, protocol=protocol)
    cells = {k: Cell.of([s.get(k, math.nan) for s in subs]) for k in REFERENCE_KEYS}
    return {"draws": len(subs), "demos": min(SUBSAMPLE_DEMOS, len(data.lengths)),
            "cells": {k: [c.mean, c.se, c.n] for k, c in cells.items()}}


def export_facts(runs: Sequence[RunRecord], scratch: Path) -> list[Facts]:
    """``harness export``: the facts of the runs' dataset where it is on this machine with their fingerprint,
    with the reference row under the State W protocol their tables show."""
    data = _load_dataset(_prints(runs))
    return [] if data is None else [kitchen_facts(data, (state_w_note(runs)[0],), scratch)]


def dataset_facts(ctx: Context) -> Facts | None:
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
    """The sub-sampled reference row under ``protocol``: the facts' (an export's) or computed
    from the local set."""
    if protocol in facts.values.get("subsampled", {}):
        return facts.values["subsampled"][protocol]
    data = _dataset(ctx)
    if data is None or data.fingerprint != facts.fingerprint:
        return None
    return ctx.once(("kitchen-subsampled", data.fingerprint, protocol), lambda: subsampled(data, protocol))


def table_labels(ctx: Context, runs: Sequence[RunRecord]) -> list[str]:
    """The label of runs trained on CPU-dependent demonstrations (``harness.report.carried.labels``), also
    said at the top of the page."""
    facts = dataset_facts(ctx)
    lines = labels(runs, {facts.key: facts} if facts else {})
    for line in lines:
        ctx.notice(line)
    return lines


def cell_label(key: Key) -> tuple[str, str]:
    return (key[1], method_label(key))


def ordered(ctx: Context) -> list[tuple[Key, list[RunRecord]]]:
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
    exact = [r for r in runs if r.metrics.get(EXACT_FLAG) == 1.0]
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
    return "subsample", (f"State W follows the subsample protocol for {len(runs) - len(exact)} of "
                         f"{len(runs)} runs (5 exact EMDs between 2000-state subsamples, biased upwards); "
                         "`harness rescore` makes them exact from their stored rollouts, and "
                         "`HARNESS_STATE_W=exact harness run --rerun` one imported from an export, which "
                         "has none"
                         + (f" ({' and '.join(already)}: {'its' if held + born == 1 else 'their'} "
                            "values by the subsample protocol are shown until every run is exact)." if already
                            else "."))


def _reference_rows(ctx: Context, columns: Sequence[Column]) -> tuple[list[Row], list[str]]:
    """The demonstrations' rows (all; sub-sampled) for ``columns``, and a note on where they come from."""
    facts = dataset_facts(ctx)
    protocol, _ = state_w_note(ctx.runs)
    sub = _subsampled(ctx, facts, protocol) if facts is not None else None
    if facts is None or sub is None:
        return [], ["Reference rows left out: the runs' demonstration set is not in the local data cache"
                    + (", nor in the export the runs come from." if ctx.carried else ".")]
    full = facts.values["demonstrations"]
    rows = [Row(("dataset", "demonstrations"),
                {c.key: Cell.of([full[c.key]]) for c in columns if c.key in full}
                | {"runs": Cell(text="")}, ranked=False)]
    cells = sub["cells"]
    rows.append(Row(("dataset", "demonstrations sub-sampled"),
                    {c.key: Cell(cells[c.key][0], cells[c.key][1], int(cells[c.key][2])) for c in columns
                     if c.key in cells} | {"runs": Cell(text=f"{sub['draws']} draws")}, ranked=False))
    note = (f"Reference rows: all {facts.values['demos']} demonstrations of {facts.name} "
            f"({facts.fingerprint}), and {sub['demos']} of them drawn without replacement ({sub['draws']} "
            "fixed-seed draws, mean ± SE over draws) scored like a method's rollouts against all of them "
            f"(State W: {protocol}).")
    if facts.source != COMPUTED:
        note += f" These rows and the dataset card: {facts.source}."
    return rows, [note]


def metric_table(ctx: Context, name: str, title: str, columns: Sequence[Column], notes: list[str],
                  reference: bool = True) -> tuple[Table, list[tuple[Key, list[RunRecord]]]]:
    in_order = ordered(ctx)
    sw_note = [state_w_note(ctx.runs)[1]] if any(c.key == "state_wasserstein" for c in columns) else []
    table = Table(name=name, title=title, label_columns=("Architecture", "Method"), columns=(*columns, RUNS),
                  notes=[*table_labels(ctx, ctx.runs), *notes, *sw_note, *overrides_note(ctx, ctx.runs)])
    for key, rs in in_order:
        table.rows.append(Row(cell_label(key), {c.key: metric_cell(rs, c.key, ctx) for c in columns}
                              | {"runs": Cell(text=str(len(rs)))}))
    if reference:
        rows, ref_notes = _reference_rows(ctx, columns)
        table.rows.extend(rows)
        table.notes.extend(ref_notes)
    return table, in_order


def dataset_card(ctx: Context) -> Item | None:
    """The card of the dataset the runs trained on, from its facts (the local cache's, or an export's)."""
    facts = dataset_facts(ctx)
    if facts is None or not facts.values.get("card"):
        return None
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for name in facts.values["card"]:
        shutil.copyfile(facts.files[name], ctx.out_dir / name)
        files.append(ctx.out_dir / name)
    return Item(f"Kitchen dataset card: {facts.name}", files, ctx.suite.name, ctx.budget,
                [f"{facts.name} ({facts.fingerprint})"], [])

"""The aim suite's tables and figure: the paper's video-game table (grouped by encoder, the human row last),
the paper beside this run, and one episode's aim trace per method.

The human row is read as the dataset's facts (:func:`aim_facts`, ``harness.report.carried``): computed from
the local demonstrations and held-out episodes where the set is there with the runs' fingerprint, else those
the export the runs come from carries."""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from envs.aim.env import TRACE_FRAMES, WINDOWS, AimEnv, window_metrics
from harness.registry import REPORTS
from harness.report.carried import Facts, carries, key_of
from harness.report.context import Context, Item, figure_item, write_table
from harness.report.figures import pyplot, save_figure
from harness.report.grid import method_label, metric_cell, overrides_note
from harness.report.table import Cell, Column, Row, Table
from harness.tracking import RunRecord

PAPER = Path(__file__).parent / "paper" / "csgo.csv"
ENCODER_LABEL = {"cnn": "6-layer CNN", "resnet18": "ResNet18"}
PAPER_ENCODER = {"cnn": "cnn6", "resnet18": "resnet18"}
METRICS = (("score", "kills_per_minute", "Game score", "higher", 1),
           *((f"w{w}", f"action_w_{w}", f"W {w}x", "lower", 2) for w in WINDOWS))

Key = tuple[str, str, str]  # encoder, method, sampler


def _cells(ctx: Context) -> dict[Key, list[RunRecord]]:
    out: dict[Key, list[RunRecord]] = defaultdict(list)
    for r in sorted(ctx.runs, key=lambda r: int(r.tags.get("seed", 0))):
        out[(r.params.get("encoder.name", "auto"), r.tags["method"], r.tags.get("sampler", "{}"))].append(r)
    methods = ctx.suite.methods()
    order = {"cnn": 0, "auto": 0, "resnet18": 1}
    return dict(sorted(out.items(), key=lambda kv: (order.get(kv[0][0], 9),
                                                   methods.index(kv[0][1]) if kv[0][1] in methods else 99,
                                                   kv[0][2])))


def aim_facts(runs: Sequence[RunRecord]) -> Facts | None:
    """What the tables read from the runs' dataset, where it is on this machine with the runs' fingerprint
    (never built here): the human row, the scripted player's held-out episodes scored against the training
    set's (their kills per minute and their action windows, the same protocol as a policy's rollouts)."""
    # a run on a fixed-seed subset records "<fingerprint>:<size>": its set is the one before the colon
    trained = {(r.tags.get("dataset", ""), r.tags.get("dataset_fingerprint", "").split(":")[0]) for r in runs}
    found = AimEnv().cached()
    if found is None or len(trained) != 1:
        return None
    data, held = found
    if trained != {(data.name, data.fingerprint.split(":")[0])}:
        return None  # another set than the runs': not their human row
    minutes = held.lengths.sum() / 16 / 60
    human = {"kills_per_minute": float(held.episodes["kills"].sum() / minutes),
             "fingerprint": data.fingerprint, "episodes": float(len(held.lengths))}
    human |= window_metrics(held.episode_actions(), data.episode_actions())
    return Facts(data.name, data.fingerprint, {"human": human, "held_out": {"name": held.name,
                                                                            "fingerprint": held.fingerprint}})


def export_facts(runs: Sequence[RunRecord], scratch: Path) -> list[Facts]:
    """``harness export``: :func:`aim_facts` of the runs' dataset, where it is here."""
    facts = aim_facts(runs)
    return [facts] if facts is not None else []


def human_row(ctx: Context) -> dict[str, float] | None:
    """The human row's values (:func:`aim_facts`), from the local data or the export the runs come from; None
    when neither has them."""
    def compute() -> dict[str, float] | None:
        facts = aim_facts(ctx.runs)
        if facts is None:
            keys = {key_of(r) for r in ctx.runs}
            facts = (next((ctx.carried[k] for k in sorted(keys) if k in ctx.carried), None) if len(keys) == 1
                     else None)
        return facts.values.get("human") if facts is not None else None
    return ctx.once(("aim-human", tuple(sorted({r.tags.get("dataset_fingerprint", "") for r in ctx.runs}))),
                    compute)


def _paper() -> dict[tuple[str, str], dict[str, str]]:
    with PAPER.open() as f:
        return {(r["encoder"], r["method"]): r for r in csv.DictReader(f)}


def encoder_overrides(ctx: Context) -> list[str]:
    """What cells ran with beyond the budget, per encoder (the shared note groups cells without it)."""
    by_encoder: dict[str, list[RunRecord]] = defaultdict(list)
    for r in ctx.runs:
        by_encoder[r.params.get("encoder.name", "auto")].append(r)
    return [f"{ENCODER_LABEL.get(enc, enc)}: {note}" for enc, runs in sorted(by_encoder.items())
            for note in overrides_note(ctx, runs)]


@REPORTS.register("aim_main")
@carries(export_facts)
def aim_main(ctx: Context) -> list[Item]:
    """The video-game table: game score and action Wasserstein at 1, 16 and 32 steps per encoder and
    method."""
    groups = _cells(ctx)
    if not groups:
        return []
    table = Table(name="aim_main", title="Aim game (the paper's video-game table): game score and action "
                  "Wasserstein, human to model", label_columns=("Encoder", "Method"),
                  columns=(*(Column(k, t, b, d) for k, _, t, b, d in METRICS),
                           Column("lat", "Latency ms", None, 1), Column("missed", "Frames missed", None, 2),
                           Column("runs", "Runs", None, 0)))
    for (enc, method, sampler), runs in groups.items():
        table.rows.append(Row((ENCODER_LABEL.get(enc, enc), method_label((method, "", sampler))), {
            **{k: metric_cell(runs, m, ctx) for k, m, *_ in METRICS},
            "lat": metric_cell(runs, "latency_ms", ctx), "missed": metric_cell(runs, "frames_missed", ctx),
            "runs": Cell(text=str(len(runs)))}))
    human = human_row(ctx)
    if human is not None:
        table.rows.append(Row(("human", "scripted player, held-out episodes"), {
            **{k: Cell(human[m], human.get(f"{m}_sd", np.nan), 1) for k, m, *_ in METRICS},
            "runs": Cell(text=f"{int(human['episodes'])} episodes")}, ranked=False))
    seconds = sorted({f"{r.metrics.get('episode_seconds', 30.0):g}" for r in ctx.runs})
    episodes = sorted({r.params.get("budget.n_eval", "?") for r in ctx.runs})
    table.notes = [
        (f"Game score: kills per minute (the paper's frags per minute), mean over {' / '.join(episodes)} "
         f"evaluation episodes of {' / '.join(seconds)} game seconds at the fixed rate (8 decisions a second "
         "at half speed, 125 ms each): a policy slower than that misses frames, its last action repeated "
         "(Frames missed), charged by the latency measured for it at the start of its evaluation (Latency "
         "ms, median at batch 1)."),
        ("W kx: exact EMD between k-step windows of executed actions (mouse dx, dy in degrees, click 0/1; "
         "windows past an episode's end dropped) and the demonstrations' windows, by the subsample protocol "
         "(mean of 5 exact EMDs on 2,000-window subsamples, which sits above the full-size value)."),
        ("human: the scripted human-like player (envs/aim/player.py) on held-out episodes, scored the "
         "same way; ± there is the subsample protocol's deviation." if human is not None else
         "human: left out, the demonstrations are not on this machine (`harness data aim`)."),
        *encoder_overrides(ctx),
    ]
    return [write_table(ctx, table, ctx.runs)]


@REPORTS.register("aim_paper")
@carries(export_facts)
def aim_paper(ctx: Context) -> list[Item]:
    """Each cell's game score and action Wasserstein beside the paper's (reference data)."""
    groups = _cells(ctx)
    if not groups:
        return []
    paper = _paper()
    cols = []
    for k, _, t, b, d in METRICS:
        cols += [Column(f"paper_{k}", f"Paper {t}", None, d), Column(k, f"Run {t}", b, d)]
    table = Table(name="aim_paper", title="Aim game: the paper's CSGO values beside this run",
                  label_columns=("Encoder", "Method"), columns=tuple(cols))
    paper_key = {"kills_per_minute": "game_score", **{f"action_w_{w}": f"wasserstein_{w}x" for w in WINDOWS}}
    for (enc, method, sampler), runs in groups.items():
        row = paper.get((PAPER_ENCODER.get(enc, enc), method))
        cells: dict[str, Cell] = {}
        for k, m, *_ in METRICS:
            cells[f"paper_{k}"] = Cell(float(row[paper_key[m]]), np.nan, 1) if row else Cell()
            cells[k] = metric_cell(runs, m, ctx)
        table.rows.append(Row((ENCODER_LABEL.get(enc, enc), method_label((method, "", sampler))), cells))
    human, row = human_row(ctx), paper.get(("baseline", "human"))
    if row is not None:
        table.rows.append(Row(("human", "paper: a high-skill player; run: the scripted player"), {
            **{f"paper_{k}": Cell(float(row[paper_key[m]]), np.nan, 1) for k, m, *_ in METRICS},
            **({k: Cell(human[m], np.nan, 1) for k, m, *_ in METRICS} if human else {})}, ranked=False))
    table.notes = [
        ("Paper: Table 3 of Pearce et al. (ICLR 2023), the real CSGO aim map with 45,000 tuples of a human "
         "player, three rollouts of 10 minutes (envs/aim/paper/); reference data, not results of this "
         "harness. This run: the open aim game, a stand-in of the same structure, so only orderings compare, "
         "not values (its kills per minute and its action units differ)."),
    ]
    return [write_table(ctx, table, ctx.runs)]


@REPORTS.register("aim_episode_figure")
def aim_episode_figure(ctx: Context) -> list[Item]:
    """Frames of the first evaluation episode of one run per cell, with each method's aim trace (view yaw
    against time); the same episode seed for every method."""
    groups = _cells(ctx)
    chosen = [(key, runs[0]) for key, runs in groups.items() if ctx.has_artifact(runs[0], "rollouts.npz")]
    if not chosen:
        return []
    plt = pyplot()
    n = len(chosen)
    fig, axes = plt.subplots(n, len(TRACE_FRAMES) + 1,
                             figsize=(2.0 * (len(TRACE_FRAMES) + 2), 1.35 * n + 0.4), squeeze=False,
                             gridspec_kw={"width_ratios": [1] * len(TRACE_FRAMES) + [2]})
    for i, ((enc, method, sampler), run) in enumerate(chosen):
        with np.load(ctx.artifact(run, "rollouts.npz")) as z:
            frames, at, angles = z["trace_frames"], z["trace_at"], z["trace_angles"]
        for j in range(len(TRACE_FRAMES)):
            ax = axes[i, j]
            ax.set_axis_off()
            if j < len(frames):
                ax.imshow(frames[j].transpose(1, 2, 0))
                if i == 0:
                    ax.set_title(f"step {int(at[j])}", fontsize=7)
        ax = axes[i, -1]
        ax.plot(np.arange(len(angles)) / 16, angles[:, 0], lw=0.8, color="crimson")
        ax.set_ylabel(f"{ENCODER_LABEL.get(enc, enc)}\n{method_label((method, '', sampler))}", fontsize=6)
        ax.tick_params(labelsize=6)
        if i == n - 1:
            ax.set_xlabel("game seconds (view yaw, degrees)", fontsize=7)
    fig.suptitle(f"Aim game: the first evaluation episode, seed 0 of each cell (budget {ctx.budget})",
                 fontsize=8)
    fig.tight_layout()
    files = save_figure(fig, ctx.out_dir / "aim_episode")
    return [figure_item(ctx, "Aim game: one episode's frames and aim trace per method", files,
                        [r for _, r in chosen])]

"""The paper's claims a suite declares (``Suite.claims``), decided from the runs by statistics, never by hand.

Each comparison of a claim is decided by a 95% confidence interval of the difference between its two
cells: a stratified bootstrap (``BOOTSTRAP`` resamples, seeded by the claim and metric) that draws the
training seeds of a cell with replacement and, where the env gives per-rollout scores
(``Env.per_rollout``), the rollouts of each drawn seed with replacement; otherwise the runs' values over
seeds. It holds when the interval lies wholly on the claimed side of 0, fails when wholly on the other,
and is inconclusive when it covers 0 (or when a per-run metric has fewer than 2 seeds a cell: no interval).
A claim is reproduced when every comparison of ``all_of`` holds and one of ``any_of`` does; not
reproduced when one of ``all_of`` fails or all of ``any_of`` fail; not run when a cell has no runs;
inconclusive otherwise. Beside each comparison: both cells' means with their intervals, the interquartile
mean of the per-rollout scores, and the probability of improvement P(a better than b).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from scipy import stats

from harness.config import stable_hash
from harness.metrics import bootstrap_means as stratified_means
from harness.metrics import percentile_interval
from harness.report.context import Context, Item, write_table
from harness.report.grid import cells, run_samples
from harness.report.table import Cell, Column, Row, Table
from harness.specs import AnyOf, CellRef, Claim, Compare
from harness.tracking import RunRecord

BOOTSTRAP = 2000
LEVEL = 0.95
VERDICTS = ("reproduced", "not reproduced", "inconclusive", "not run")


@dataclass
class Samples:
    """One cell's scores on one metric: per run, its per-rollout scores (or its one value)."""

    per_run: list[np.ndarray]
    per_rollout: bool

    @property
    def mean(self) -> float:
        return float(np.mean([r.mean() for r in self.per_run]))


def bootstrap_means(s: Samples, rng: np.random.Generator, n: int = BOOTSTRAP) -> np.ndarray:
    """``n`` stratified bootstrap means of a cell (``harness.metrics.bootstrap_means``)."""
    return stratified_means(s.per_run, rng, n, s.per_rollout)


def interval(values: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    return percentile_interval(values, level)


def probability_of_improvement(a: Samples, b: Samples, higher: bool = True) -> float:
    """P(X > Y) + P(X = Y) / 2 for X a score of ``a`` and Y one of ``b`` (pooled over seeds)."""
    x, y = np.concatenate(a.per_run), np.concatenate(b.per_run)
    if not higher:
        x, y = -x, -y
    y_sorted = np.sort(y)
    below = np.searchsorted(y_sorted, x, side="left")
    equal = np.searchsorted(y_sorted, x, side="right") - below
    return float((below + 0.5 * equal).sum() / (len(x) * len(y)))


def iqm(s: Samples) -> float:
    """The interquartile mean of the pooled scores (the middle 50%)."""
    return float(stats.trim_mean(np.concatenate(s.per_run), 0.25))


@dataclass
class Decision:
    compare: Compare
    verdict: str  # holds, fails, inconclusive, not run
    a_mean: float = np.nan
    b_mean: float = np.nan
    a_ci: tuple[float, float] = (np.nan, np.nan)
    b_ci: tuple[float, float] = (np.nan, np.nan)
    diff_ci: tuple[float, float] = (np.nan, np.nan)
    p_improve: float = np.nan
    a_iqm: float = np.nan
    b_iqm: float = np.nan
    why: str = ""


def decide(c: Compare, a: Samples | None, b: Samples | None, seed: int) -> Decision:
    if a is None or b is None:
        missing = [ref for ref, s in ((c.a, a), (c.b, b)) if s is None]
        return Decision(c, "not run", why="no runs of " + ", ".join(cell_name(r) for r in missing))
    rng = np.random.default_rng(seed)
    ma, mb = bootstrap_means(a, rng), bootstrap_means(b, rng)
    sign = 1.0 if c.better == "higher" else -1.0
    if c.ratio is not None:  # the interval of the ratio of means, against the claimed range
        with np.errstate(divide="ignore", invalid="ignore"):
            lo, hi = interval(ma / mb)
    else:
        lo, hi = interval(sign * (ma - mb))
    d = Decision(c, "", a.mean, b.mean, interval(ma), interval(mb), (lo, hi),
                 probability_of_improvement(a, b, c.better == "higher"), iqm(a), iqm(b))
    if not (a.per_rollout and b.per_rollout) and min(len(a.per_run), len(b.per_run)) < 2:
        d.verdict, d.why = "inconclusive", "one seed of a per-run metric: no interval"
    elif c.ratio is not None:
        r_lo, r_hi = c.ratio
        d.verdict = ("holds" if r_lo <= lo and hi <= r_hi else "fails" if hi < r_lo or lo > r_hi
                     else "inconclusive")
    elif lo > 0:
        d.verdict = "holds"
    elif hi < 0:
        d.verdict = "fails"
    else:
        d.verdict = "inconclusive"
    return d


@dataclass
class GroupDecision:
    """An ``AnyOf`` group: holds when one option holds, fails when all that ran fail, not run when none
    ran."""

    options: list[Decision]
    verdict: str = ""

    def __post_init__(self) -> None:
        ran = [d for d in self.options if d.verdict != "not run"]
        if not ran:
            self.verdict = "not run"
        elif any(d.verdict == "holds" for d in ran):
            self.verdict = "holds"
        elif all(d.verdict == "fails" for d in ran):
            self.verdict = "fails"
        else:
            self.verdict = "inconclusive"


def combine(all_of: list[Decision | GroupDecision], any_of: list[Decision]) -> str:
    """The claim's verdict on the comparisons whose cells ran (how many did not is said beside it); "not run"
    when none did, or when a claim with ``any_of`` has none of those run."""
    ran_all = [d for d in all_of if d.verdict != "not run"]
    ran_any = [d for d in any_of if d.verdict != "not run"]
    missing = len(all_of) + len(any_of) - len(ran_all) - len(ran_any)
    if (not ran_all and not ran_any) or (all_of and not ran_all) or (any_of and not ran_any):
        return "not run"
    if any(d.verdict == "fails" for d in ran_all) or (ran_any and all(d.verdict == "fails" for d in ran_any)):
        verdict = "not reproduced"
    elif (all(d.verdict == "holds" for d in ran_all)
          and (not ran_any or any(d.verdict == "holds" for d in ran_any))):
        verdict = "reproduced"
    else:
        verdict = "inconclusive"
    return verdict + (f" ({missing} of {len(all_of) + len(any_of)} comparisons not run)" if missing else "")


def cell_name(ref: CellRef) -> str:
    opts = ", ".join(f"{k}={v}" for k, v in (ref.sampler or ()))
    return (f"{ref.method}{f' ({opts})' if opts else ''} on "
            f"{ref.arch}{f' with {ref.encoder}' if ref.encoder else ''}")


class _Cells:
    """The context's runs by cell, and each cell's samples of a metric (per-rollout where the env has
    them)."""

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.by = cells(ctx.runs)  # sampler tags are the job's options as JSON, keys sorted

    def runs(self, ref: CellRef) -> list[RunRecord]:
        """The cell's runs: its exact sampler options, or (``sampler`` None) the method's one cell on the
        architecture, its default-sampler cell when it has several (a budget may set a sampler option)."""
        found = {s: [r for r in runs if ref.encoder is None or r.params.get("encoder.name") == ref.encoder]
                 for (m, a, s), runs in self.by.items() if m == ref.method and a == ref.arch}
        found = {s: runs for s, runs in found.items() if runs}
        if ref.sampler is not None:
            return found.get(json.dumps(dict(sorted(ref.sampler))), [])
        if len(found) == 1:
            return next(iter(found.values()))
        return found.get("{}", [])

    def samples(self, ref: CellRef, metric: str) -> Samples | None:
        runs = [r for r in self.runs(ref) if metric in r.metrics]
        if not runs:
            return None
        return Samples(*run_samples(runs, metric, self.ctx))


def evaluate_claim(claim: Claim, cells: _Cells) -> tuple[str, list[Decision | GroupDecision], list[Decision]]:
    def one(c: Compare) -> Decision:
        return decide(c, cells.samples(c.a, c.metric), cells.samples(c.b, c.metric),
                      int(stable_hash([claim.id, c.metric, cell_name(c.a), cell_name(c.b)]), 16) % 2**32)

    all_of = [GroupDecision([one(o) for o in c.options]) if isinstance(c, AnyOf) else one(c)
              for c in claim.all_of]
    any_of = [one(c) for c in claim.any_of]
    return combine(all_of, any_of), all_of, any_of


def _head(c: Compare) -> str:
    if c.ratio is not None:
        return f"{cell_name(c.a)} / {cell_name(c.b)} on {c.metric} within [{c.ratio[0]:g}, {c.ratio[1]:g}]"
    return f"{cell_name(c.a)} {'>' if c.better == 'higher' else '<'} {cell_name(c.b)} on {c.metric}"


def _fmt(d: Decision | GroupDecision) -> str:
    if isinstance(d, GroupDecision):
        return f"at least one of ({'; '.join(_fmt(o) for o in d.options)}): {d.verdict}"
    head = _head(d.compare)
    if d.verdict == "not run":
        return f"{head}: not run ({d.why})"
    cells = (f"{head}: {d.a_mean:.3g} [{d.a_ci[0]:.3g}, {d.a_ci[1]:.3g}] vs {d.b_mean:.3g} [{d.b_ci[0]:.3g}, "
             f"{d.b_ci[1]:.3g}]")
    if d.compare.ratio is not None:
        text = f"{cells}, ratio CI [{d.diff_ci[0]:.3g}, {d.diff_ci[1]:.3g}]: {d.verdict}"
    else:
        text = (f"{cells}, difference CI [{d.diff_ci[0]:.3g}, {d.diff_ci[1]:.3g}], P(improvement) "
                f"{d.p_improve:.2f}, IQM {d.a_iqm:.3g} vs {d.b_iqm:.3g}: {d.verdict}")
    return text + (f" ({d.why})" if d.why else "")


def claims_report(ctx: Context) -> list[Item]:
    """claims.md / .tex of a suite's runs under one budget: each claim, the numbers behind it, its verdict."""
    if not ctx.suite.claims:
        return []
    cells = _Cells(ctx)
    table = Table(name="claims", title=f"The paper's claims on the {ctx.suite.name} runs",
                  label_columns=("Claim", "Verdict"),
                  columns=(Column("what", "Claim and the numbers behind it"),))
    details = []
    for claim in ctx.suite.claims:
        verdict, all_of, any_of = evaluate_claim(claim, cells)
        table.rows.append(Row((claim.id, verdict), {"what": Cell(text=f"{claim.sentence} ({claim.where})")},
                              ranked=False))
        details += [f"{claim.id}: {_fmt(d)}" for d in all_of if d.verdict != "not run"]
        details += [f"{claim.id}, at least one of: {_fmt(d)}" for d in any_of if d.verdict != "not run"]
        flat = [o for d in all_of for o in (d.options if isinstance(d, GroupDecision) else [d])] + any_of
        not_run = [d for d in flat if d.verdict == "not run"]
        if not_run:
            details.append(f"{claim.id}, not run: " + "; ".join(
                f"{cell_name(d.compare.a)} vs {cell_name(d.compare.b)} ({d.compare.metric})"
                for d in not_run))
    table.notes = [
        (f"Verdicts from {LEVEL:.0%} confidence intervals of each compared difference, by a stratified "
         f"bootstrap ({BOOTSTRAP} resamples, seeded) over training seeds and, where the env stores them, "
         "rollouts (harness/report/claims.py); a comparison holds when its interval lies wholly on the "
         "claimed side of 0. Cells: mean [95% interval]."),
        *details,
    ]
    return [write_table(ctx, table, ctx.runs)]

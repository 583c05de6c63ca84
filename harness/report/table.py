"""A table model that knows nothing about output formats."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from harness.metrics import mean_se


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    better: str | None = None  # "higher", "lower" or None (not ranked)
    digits: int = 3

    def __post_init__(self) -> None:
        if self.better not in (None, "higher", "lower"):
            raise ValueError(f"column {self.key}: better must be higher, lower or None")


@dataclass(frozen=True)
class Cell:
    """Mean +- standard error over ``n`` values (seeds); ``text`` for a label cell."""

    mean: float = math.nan
    se: float = math.nan
    n: int = 0
    text: str | None = None
    #: 95% bootstrap interval of the mean, over seeds and rollouts where they are kept (None: no interval)
    ci: tuple[float, float] | None = None
    #: the MLflow run ids the values come from
    runs: tuple[str, ...] = ()

    @staticmethod
    def of(values: Sequence[float]) -> Cell:
        m, s = mean_se(list(values))
        return Cell(m, s, sum(1 for v in values if not math.isnan(v)))

    @property
    def empty(self) -> bool:
        return self.text is None and (self.n == 0 or math.isnan(self.mean))


@dataclass
class Row:
    label: tuple[str, ...]
    cells: dict[str, Cell]
    #: False for reference rows (the demonstrations, the paper): never marked best
    ranked: bool = True


@dataclass
class Table:
    name: str
    title: str
    label_columns: tuple[str, ...]
    columns: tuple[Column, ...]
    rows: list[Row] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: the Markdown and LaTeX cells also give each cell's interval, where it has one (the page always does)
    intervals: bool = False

    def best(self, key: str) -> set[int]:
        """Indices of the rows holding the best mean of a ranked column."""
        col = next(c for c in self.columns if c.key == key)
        if col.better is None:
            return set()
        vals = [(i, r.cells[key].mean) for i, r in enumerate(self.rows)
                if r.ranked and key in r.cells and not r.cells[key].empty]
        if not vals:
            return set()
        pick = max if col.better == "higher" else min
        target = round(pick(v for _, v in vals), col.digits)
        return {i for i, v in vals if round(v, col.digits) == target}

    def with_interval(self, i: int, col: Column) -> str:
        """``formatted`` and, for a table of ``intervals``, the cell's interval after it."""
        text = self.formatted(i, col)
        c = self.rows[i].cells.get(col.key, Cell())
        if self.intervals and text and c.text is None and c.ci is not None:
            return f"{text} [{c.ci[0]:.{col.digits}f}, {c.ci[1]:.{col.digits}f}]"
        return text

    def formatted(self, i: int, col: Column) -> str:
        c = self.rows[i].cells.get(col.key, Cell())
        if c.text is not None:
            return c.text
        if c.empty:
            return ""
        if c.n > 1:
            return f"{c.mean:.{col.digits}f} ± {c.se:.{col.digits}f}"
        return f"{c.mean:.{col.digits}f}"

"""Figure output: every figure is saved as PNG and PDF (matplotlib's Agg backend, no display), through
:func:`savefig`, which leaves out what would change between machines and days: the PDF's creation date and
both formats' software versions, so the same figure gives the same bytes (a page rebuilt elsewhere is the
same, file for file).

The same bytes on every CPU also need :func:`snap_layout`. A PDF writes path coordinates rounded to 6
decimals, and ``tight_layout`` puts an axes' edges where the text's extents put them (FreeType measures in
1/64 of a pixel at the figure's 100 dpi): often exactly half way between two 6-decimal numbers. Which way
such a coordinate rounds then hangs on the last bit of the transforms' arithmetic, and that differs between
CPUs (NumPy's ``log10`` for a log axis and OpenBLAS's matrix products choose their kernels by the CPU). Each
axes' edges are moved by at most 0.005 pt, onto a grid far from any such tie, before saving; nothing visible
moves. Other coordinates (data points, tick labels) are not on ties by construction, so a last-bit
difference flips one of their written digits only by rare chance."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: the metadata matplotlib writes by default that a figure's bytes must not carry (None leaves a key out):
#: PDF: /CreationDate (the time of the save), /Creator and /Producer (matplotlib's version); PNG: the
#: Software text chunk (matplotlib's version)
METADATA: dict[str, dict[str, None]] = {"pdf": {"CreationDate": None, "Creator": None, "Producer": None},
                                        "png": {"Software": None}}


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend, imported when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: the grid :func:`snap_layout` puts each axes' edges on: (k + SNAP_OFFSET) / SNAP_PER_PT points, k whole
SNAP_PER_PT = 100
#: a quarter step off the hundredths: an edge is then never half way between two pixels (Agg rounds a spine to
#: the pixel grid at the half) at any dpi that is not a multiple of 64, nor on a PDF's 6-decimal tie
SNAP_OFFSET = 0.25


def _snapped(frac: float, size_pt: float) -> float:
    return (round(frac * size_pt * SNAP_PER_PT - SNAP_OFFSET) + SNAP_OFFSET) / SNAP_PER_PT / size_pt


@contextmanager
def snap_layout(fig: Any) -> Iterator[None]:
    """Within the block, each axes' edges of ``fig`` lie on the grid of :data:`SNAP_PER_PT` and
    :data:`SNAP_OFFSET` (moved at most half a step). A layout engine is run once and switched off for the
    block, so that saving does not lay the figure out again (after a one-off ``tight_layout`` it is a
    placeholder that does nothing); the engine and each axes' in-layout flag are put back after it. An axes
    with a fixed aspect is drawn inside its snapped box, where its aspect puts it."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")
    width, height = (float(v) * 72.0 for v in fig.get_size_inches())
    in_layout = [ax.get_in_layout() for ax in fig.axes]
    for ax in fig.axes:
        x0, y0, x1, y1 = (float(v) for v in ax.get_position(original=True).extents)
        x0, x1, y0, y1 = _snapped(x0, width), _snapped(x1, width), _snapped(y0, height), _snapped(y1, height)
        ax.set_position((x0, y0, x1 - x0, y1 - y0))  # also takes it out of a later layout: put back below
    try:
        yield
    finally:
        for ax, flag in zip(fig.axes, in_layout, strict=True):
            ax.set_in_layout(flag)
        if engine is not None:
            fig.set_layout_engine(engine)


def savefig(fig: Any, path: Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, ...)`` in the format of ``path``'s suffix, without a date or a software version,
    its layout snapped (:func:`snap_layout`)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    with snap_layout(fig):
        fig.savefig(path, format=fmt, metadata=METADATA.get(fmt), **kwargs)
    return path


def save_figure(fig: Any, stem: Path, dpi: int = 130) -> list[Path]:
    """Save ``fig`` as ``stem.png`` and ``stem.pdf`` (suffixes appended: a stem may hold dots) and close
    it."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    files = [stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".pdf")]
    savefig(fig, files[0], dpi=dpi)
    savefig(fig, files[1])
    pyplot().close(fig)
    return files

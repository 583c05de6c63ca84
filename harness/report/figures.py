"""Figure output: every figure is saved as PNG and PDF (matplotlib's Agg backend, no display), through
:func:`savefig`, which leaves out what would change between machines and days: the PDF's creation date and
both formats' software versions, so the same figure gives the same bytes (a page rebuilt elsewhere is the
same, file for file).

The same bytes on every CPU also need :func:`snap_layout`. A PDF writes path coordinates rounded to 6
decimals, and ``tight_layout`` puts an axes' edges where the font metrics (1/64 of a point) put them: often
exactly half way between two 6-decimal numbers. Which way such a coordinate rounds then hangs on the last
bit of the transforms' arithmetic, and that differs between CPUs (NumPy's ``log10`` for a log axis and
OpenBLAS's matrix products choose their kernels by the CPU). Each axes' edges are moved to the nearest
hundredth of a point before saving, far from any such tie; nothing visible moves."""

from __future__ import annotations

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


#: the grid :func:`snap_layout` puts each axes' edges on: this many steps to a point
SNAP_PER_PT = 100


def snap_layout(fig: Any) -> None:
    """Move each axes' edges of ``fig`` to the nearest 1/:data:`SNAP_PER_PT` of a point (a layout engine is
    run once and then switched off, so that saving does not lay the figure out again; after a one-off
    ``tight_layout`` the engine is a placeholder that does nothing)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")
    width, height = (float(v) * 72.0 for v in fig.get_size_inches())
    for ax in fig.axes:
        x0, y0, x1, y1 = (float(v) for v in ax.get_position(original=True).extents)
        x0, x1 = (round(v * width * SNAP_PER_PT) / SNAP_PER_PT / width for v in (x0, x1))
        y0, y1 = (round(v * height * SNAP_PER_PT) / SNAP_PER_PT / height for v in (y0, y1))
        ax.set_position((x0, y0, x1 - x0, y1 - y0))


def savefig(fig: Any, path: Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, ...)`` in the format of ``path``'s suffix, without a date or a software version,
    its layout snapped (:func:`snap_layout`)."""
    path = Path(path)
    snap_layout(fig)
    fmt = path.suffix.lstrip(".").lower()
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

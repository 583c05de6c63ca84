"""Figure output: every figure is saved as PNG and PDF (matplotlib's Agg backend, no display), through
:func:`savefig`, which leaves out what would change between machines and days: the PDF's creation date and
both formats' software versions, so the same figure gives the same bytes (a page rebuilt elsewhere is the
same, file for file)."""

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


def savefig(fig: Any, path: Path, **kwargs: Any) -> Path:
    """``fig.savefig(path, ...)`` in the format of ``path``'s suffix, without a date or a software version."""
    path = Path(path)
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

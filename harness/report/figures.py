"""Figure output: every figure is saved as PNG and PDF."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")


def save_figure(fig, stem: Path, dpi: int = 130) -> list[Path]:
    stem.parent.mkdir(parents=True, exist_ok=True)
    files = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    fig.savefig(files[0], dpi=dpi)
    fig.savefig(files[1])
    return files

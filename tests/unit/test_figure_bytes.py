"""A saved figure's bytes do not hang on the last bit of the CPU's arithmetic.

Another CPU takes other kernels for NumPy's ``log10`` (a log axis) and OpenBLAS's matrix products (every
composed transform), and so may round them one unit in the last place (ulp) the other way where they round
at all. Here both are made to do that (the logarithms up and down) on a figure laid out like the kitchen
learning curves (four panels, two on a log scale, ``tight_layout``): the PDF and PNG must come out the same.
Without :func:`snap_layout` the same perturbation moves a coordinate of that figure's PDF (checked too, so the
perturbation is known to bite).
"""

from __future__ import annotations

import contextlib
from fractions import Fraction
from pathlib import Path

import matplotlib.scale
import numpy as np
import pytest

from harness.report import figures


def _learning_curves_like(out: Path) -> dict[str, bytes]:
    plt = figures.pyplot()
    rng = np.random.default_rng(0)
    xs = np.geomspace(4_000, 4_096_000, 12)
    fig, axes = plt.subplots(1, 4, figsize=(20, 3.6))
    for i, ax in enumerate(axes):
        for k in range(3):
            ys = np.abs(rng.normal(1.0 + k, 0.3, xs.size)) * (np.geomspace(1, 0.01, xs.size) if i >= 2 else 1)
            ax.plot(xs, ys, lw=1.4, marker=None if i >= 2 else "o", ms=3, label=f"method {k}")
            ax.fill_between(xs, ys * 0.9, ys * 1.1, alpha=0.2, lw=0)
        ax.set(xscale="log", xlabel="training samples", title=f"panel {i}")
        if i >= 2:
            ax.set_yscale("log")
    axes[0].legend(fontsize=6)
    fig.suptitle("learning curves (mean over seeds, band: their range)", fontsize=9)
    fig.tight_layout()
    files = figures.save_figure(fig, out / "curves")
    return {f.suffix: f.read_bytes() for f in files}


def _other_rounding(exact: Fraction, got: float) -> float:
    """The float on the other side of ``exact`` from ``got`` (``got`` itself where it is exact)."""
    if Fraction(got) == exact:
        return got
    return float(np.nextafter(got, np.inf if Fraction(got) < exact else -np.inf))


def _one_ulp(direction: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another CPU's arithmetic: a log axis's ``log10`` and its inverse one ulp towards ``direction``
    (where the value is not a whole number) and every small matrix product (the composed transforms) rounded
    to the other side of the exact value wherever it is inexact."""

    def off(transform):
        def perturbed(self, values):
            out = np.asarray(transform(self, values), dtype=float)
            return np.where(np.isfinite(out) & (out != np.round(out)), np.nextafter(out, direction), out)
        return perturbed

    dot = np.dot

    def dot_off(a, b, *args, **kwargs):
        out = dot(a, b, *args, **kwargs)
        a, b = np.asarray(a), np.asarray(b)
        if args or kwargs or not (a.shape == b.shape == (3, 3) and out.dtype == np.float64):
            return out
        exact = [[sum(Fraction(a[i, k]) * Fraction(b[k, j]) for k in range(3)) for j in range(3)]
                 for i in range(3)]
        return np.array([[_other_rounding(exact[i][j], out[i, j]) for j in range(3)] for i in range(3)])

    for cls in (matplotlib.scale.LogTransform, matplotlib.scale.InvertedLogTransform):
        monkeypatch.setattr(cls, "transform_non_affine", off(cls.transform_non_affine))
    monkeypatch.setattr(np, "dot", dot_off)


def _plain_and_perturbed(out: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[dict, dict[str, dict]]:
    """The figure's bytes as saved here, and with the arithmetic rounded one ulp "up" and "down"."""
    plain, perturbed = _learning_curves_like(out / "plain"), {}
    for name, direction in (("up", np.inf), ("down", -np.inf)):
        with monkeypatch.context() as m:
            _one_ulp(direction, m)
            perturbed[name] = _learning_curves_like(out / name)
    return plain, perturbed


def test_a_figure_saves_the_same_bytes_when_the_arithmetic_rounds_one_ulp_either_way(tmp_path, monkeypatch):
    want, perturbed = _plain_and_perturbed(tmp_path, monkeypatch)
    for name, got in perturbed.items():
        assert got == want, f"rounding one ulp {name} changed the saved figure"


def test_without_the_snap_the_same_perturbation_changes_the_pdf(tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "snap_layout", lambda fig: contextlib.nullcontext())
    want, perturbed = _plain_and_perturbed(tmp_path, monkeypatch)
    assert any(got[".pdf"] != want[".pdf"] for got in perturbed.values())


def test_the_snap_puts_each_axes_edge_on_its_grid_off_every_half_pixel_and_then_puts_the_layout_back():
    plt = figures.pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(7.3, 4.1))
    for ax in axes.flat:
        ax.set_title("a title")
    fig.tight_layout()
    engine = fig.get_layout_engine()
    before = [ax.get_position().extents for ax in fig.axes]
    size = np.tile(fig.get_size_inches() * 72, 2)
    with figures.snap_layout(fig):
        for ax, was in zip(fig.axes, before, strict=True):
            pts = ax.get_position().extents * size
            steps = pts * figures.SNAP_PER_PT - figures.SNAP_OFFSET
            np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
            assert np.all(np.abs(pts - was * size) <= 0.5 / figures.SNAP_PER_PT + 1e-9)
            for dpi in (72, 100, 110, 130, 300):  # Agg puts a spine on the pixel grid, rounding at the half
                px = pts * dpi / 72
                assert np.all(np.abs(px - np.floor(px) - 0.5) > 1e-6), dpi
    assert all(ax.get_in_layout() for ax in fig.axes)
    assert fig.get_layout_engine() is engine
    plt.close(fig)

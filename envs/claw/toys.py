"""Toy outlines for the claw game: exact point-in-toy tests, all non-convex.

Coordinates are the unit square, x to the right and y up. Every shape answers
``contains(x, y)`` on arrays, so grabbing, sampling and rendering share one definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.portable import cos, sin


@dataclass(frozen=True)
class Star:
    """A k-pointed star: radius r(theta) = r * (1 - depth * (1 + cos(k (theta - rot))) / 2)."""

    cx: float
    cy: float
    r: float
    k: int = 5
    depth: float = 0.5
    rot: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # cos(k (theta - rot)) without np.arctan2 / np.cos (other implementations on AVX-512 CPUs): the real
        # part of ((dx + i dy) / rho)^k e^(-i k rot), by products in a fixed order
        dx, dy = np.asarray(x - self.cx, dtype=np.float64), np.asarray(y - self.cy, dtype=np.float64)
        d2 = dx * dx + dy * dy
        rho = np.sqrt(d2)
        centre = rho == 0  # arctan2(0, 0) = 0
        safe = np.where(centre, 1.0, rho)
        u, v = np.where(centre, 1.0, dx / safe), np.where(centre, 0.0, dy / safe)
        re, im = u, v
        for _ in range(self.k - 1):
            re, im = re * u - im * v, re * v + im * u
        cos_k = re * cos(self.k * self.rot) + im * sin(self.k * self.rot)
        rad = self.r * (1 - self.depth * (1 - cos_k) / 2)
        return d2 <= rad * rad


@dataclass(frozen=True)
class Crescent:
    """A disk with an offset disk cut out of it."""

    cx: float
    cy: float
    r: float
    cut_dx: float
    cut_dy: float
    cut_r: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = (x - self.cx) ** 2 + (y - self.cy) ** 2 <= self.r**2
        cut = (x - self.cx - self.cut_dx) ** 2 + (y - self.cy - self.cut_dy) ** 2 <= self.cut_r**2
        return inside & ~cut


@dataclass(frozen=True)
class Ring:
    """An annulus: a grab in the hole misses."""

    cx: float
    cy: float
    r_out: float
    r_in: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d2 = (x - self.cx) ** 2 + (y - self.cy) ** 2
        return (d2 <= self.r_out**2) & (d2 >= self.r_in**2)


@dataclass(frozen=True)
class Cross:
    """A plus sign: two bars of half-length ``arm`` and half-width ``half_w``, rotated by ``rot``."""

    cx: float
    cy: float
    arm: float
    half_w: float
    rot: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = cos(self.rot), sin(self.rot)
        u = c * (x - self.cx) + s * (y - self.cy)
        v = -s * (x - self.cx) + c * (y - self.cy)
        bar1 = (np.abs(u) <= self.arm) & (np.abs(v) <= self.half_w)
        bar2 = (np.abs(v) <= self.arm) & (np.abs(u) <= self.half_w)
        return bar1 | bar2


@dataclass(frozen=True)
class LShape:
    """An L: a vertical bar and a horizontal foot sharing the bottom-left corner (cx, cy)."""

    cx: float
    cy: float
    length: float
    width: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        dx, dy = x - self.cx, y - self.cy
        upright = (dx >= 0) & (dx <= self.width) & (dy >= 0) & (dy <= self.length)
        foot = (dx >= 0) & (dx <= self.length) & (dy >= 0) & (dy <= self.width)
        return upright | foot


Toy = Star | Crescent | Ring | Cross | LShape

TOY_COLOURS = {
    Star: (236, 180, 40),
    Crescent: (70, 140, 220),
    Ring: (220, 80, 90),
    Cross: (80, 180, 110),
    LShape: (160, 100, 200),
}

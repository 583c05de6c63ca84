"""The column-generation pricing pass (``harness.metrics.transport``): every pair of two point sets visited
once, its Euclidean distance computed in float64 and compared with the dual potentials, without an n x m
matrix.

A numba kernel walks 64-row blocks against 1024-column tiles: BLAS gives the tile's dot products (64 x 1024
float64, in L2), then one fused loop turns them into distances and keeps per row the ``k_row`` smallest
c_ij - v_j and per column the ``k_col`` smallest c_ij - u_i - v_j (insertion into short sorted lists). The row
range is split among threads (the GIL released), each with its own column lists, merged at the end; BLAS runs
single-threaded inside them; several times faster than torch tiles with topk (docs/benchmarks.md)."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

ROWS, COLS = 64, 1024


def _price_rows(x, yt, xn, yn, u, v, start, stop, row_val, row_idx, col_val,  # pragma: no cover - jit
                col_idx):
    m = yt.shape[1]
    kr, kc = row_val.shape[1], col_val.shape[0]
    for s in range(start, stop, ROWS):
        e = min(stop, s + ROWS)
        for c0 in range(0, m, COLS):
            c1 = min(m, c0 + COLS)
            dots = np.dot(x[s:e], np.ascontiguousarray(yt[:, c0:c1]))
            for ii in range(e - s):
                i = s + ii
                xi, ui = xn[i], u[i]
                rv, ri = row_val[i], row_idx[i]
                worst = rv[kr - 1]
                for jj in range(c1 - c0):
                    j = c0 + jj
                    d2 = xi + yn[j] - 2.0 * dots[ii, jj]
                    w = (math.sqrt(d2) if d2 > 0.0 else 0.0) - v[j]
                    if w < worst:
                        k = kr - 1
                        while k > 0 and rv[k - 1] > w:
                            rv[k], ri[k] = rv[k - 1], ri[k - 1]
                            k -= 1
                        rv[k], ri[k] = w, j
                        worst = rv[kr - 1]
                    r = w - ui
                    if r < col_val[kc - 1, j]:
                        k = kc - 1
                        while k > 0 and col_val[k - 1, j] > r:
                            col_val[k, j], col_idx[k, j] = col_val[k - 1, j], col_idx[k - 1, j]
                            k -= 1
                        col_val[k, j], col_idx[k, j] = r, i


try:  # compiled once per machine into numba's cache (beside this file, else the user's cache folder)
    _price_rows = njit(nogil=True, cache=True)(_price_rows)
except RuntimeError:  # no writable cache folder (a read-only install and home): compiled in each process
    _price_rows = njit(nogil=True)(_price_rows)


def price(x: np.ndarray, yt: np.ndarray, xn: np.ndarray, yn: np.ndarray, u: np.ndarray, v: np.ndarray,
          k_row: int, k_col: int, threads: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(row_val, row_idx) (n, k_row): each row's smallest c_ij - v_j, ascending, and their columns;
    (col_val, col_idx) (k_col, m): each column's smallest c_ij - u_i - v_j and their rows. ``yt`` is y
    transposed (d, m), C-contiguous; ``xn``, ``yn`` the squared norms."""
    from threadpoolctl import threadpool_limits

    n, m = len(x), yt.shape[1]
    k_row, k_col = min(k_row, m), min(k_col, n)
    row_val, row_idx = np.full((n, k_row), math.inf), np.zeros((n, k_row), np.int64)
    threads = max(1, min(threads, n // ROWS + 1))
    cols = [(np.full((k_col, m), math.inf), np.zeros((k_col, m), np.int64)) for _ in range(threads)]
    bounds = np.linspace(0, n, threads + 1).astype(np.int64)
    u, v = np.ascontiguousarray(u, np.float64), np.ascontiguousarray(v, np.float64)

    def part(p: int) -> None:
        _price_rows(x, yt, xn, yn, u, v, bounds[p], bounds[p + 1], row_val, row_idx, *cols[p])

    with threadpool_limits(1, user_api="blas"):
        if threads == 1:
            part(0)
        else:
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(part, range(threads)))
    col_val, col_idx = np.concatenate([c[0] for c in cols]), np.concatenate([c[1] for c in cols])
    if threads > 1:
        order = np.argsort(col_val, axis=0, kind="stable")[:k_col]
        col_val, col_idx = np.take_along_axis(col_val, order, 0), np.take_along_axis(col_idx, order, 0)
    return row_val, row_idx, col_val, col_idx

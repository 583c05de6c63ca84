"""Earth mover's distances between point clouds (uniform weights, Euclidean ground cost).

``emd_exact`` solves the transport problem exactly with POT's network simplex and never returns
a value from a run that stopped early: POT's default iteration cap (100000) silently stops
before optimality from about 4000 x 4000 points (result code 3, a warning only, 0.5-2% off),
so the cap here grows with the problem, an unconverged run is retried with a 10x larger cap,
and a second failure raises.

A dense solve needs the full cost matrix: 8000 x 8000 points took about 60 s and 3 GB here, so the
paper's sizes (28,000 rollout states against 130,000 demonstration states: 3.7e9 pairs) need another
route. ``emd_column_generation`` solves them exactly without the matrix: a min-cost flow (OR-tools' cost
scaling; POT's sparse network simplex where OR-tools is absent) on a set of candidate pairs (each row's and
column's best pairs under first dual potentials, and a north-west-corner coupling along the first principal
axis that makes the restricted problem feasible; the first potentials are, on large problems, the optimal
duals of the same problem on a quarter of each side, solved the same way and lifted to every point by
c-transforms, and on small ones those of a coarse problem between k-means centres), then one pass over every
pair prices them with the duals and
adds the violated ones, warm-starting the next solve from the last potentials, until the restricted
optimum is certified: the c-transform of the duals (u_i = min_j c_ij - v_j over all pairs) is a feasible
dual whose objective is a lower bound, and the restricted optimum an upper bound, so the value is
exact to their gap (plus the float64 rounding of the distances, bounded and added).

``state_wasserstein`` is exact by default (dense where the matrix fits, column generation above);
``protocol="subsample"`` keeps the earlier protocol: exact EMD between fixed-seed subsamples of
``sample_size`` points drawn without replacement from each side, ``repeats`` times, the mean and
the standard deviation over repeats. A subsample's EMD is biased upwards against the full sets' (more
so for smaller subsamples; docs/metrics.md), so its values are comparable only at the same protocol.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: the subsample protocol's defaults (docs/metrics.md)
SAMPLE_SIZE = 2000
REPEATS = 5
#: the largest problem solved with a dense cost matrix (4000 x 4000 points: 128 MB, seconds)
DENSE_PAIRS = 16_000_000
PROTOCOLS = ("exact", "subsample")
#: column generation: above this many pairs its first duals come from the same solve on 1/SUBSAMPLE of each
#: side (``_first_duals``); the first candidates are each row's POOL_ROW and each column's POOL_COL best pairs
MULTISCALE_PAIRS = 40_000_000
SUBSAMPLE = 4
POOL_ROW, POOL_COL = 32, 8


class SolverError(RuntimeError):
    """The exact transport solver stopped before optimality even with a raised iteration cap."""


def emd_exact(a: np.ndarray, b: np.ndarray, cost: np.ndarray) -> float:
    """Exact optimal-transport cost between weights ``a`` and ``b`` under ``cost`` (POT ``emd2``)."""
    import ot

    cap = max(100_000, 50 * cost.size)
    for attempt in range(2):
        value, log = ot.emd2(a, b, cost, numItermax=cap, log=True)
        if log.get("result_code") == 1:  # OPTIMAL
            return float(value)
        cap *= 10
    raise SolverError(f"EMD on a {cost.shape[0]} x {cost.shape[1]} problem did not converge "
                      f"(result code {log.get('result_code')}: {log.get('warning')})")


def wasserstein_points(x: np.ndarray, y: np.ndarray) -> float:
    """Exact W1 between two point clouds with uniform weights (the full cost matrix is built)."""
    import ot

    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    cost = ot.dist(x, y, metric="euclidean")
    return emd_exact(np.full(len(x), 1.0 / len(x)), np.full(len(y), 1.0 / len(y)), cost)


@dataclass(frozen=True)
class Certificate:
    """How a column-generation value was proved: ``upper`` is the restricted optimum (the value), ``lower``
    the c-transform dual bound less the distances' rounding bound, so the exact value lies in between."""

    upper: float
    lower: float
    rounds: int
    pairs: int
    seconds: float

    @property
    def gap(self) -> float:
        return self.upper - self.lower


def emd_column_generation(x: np.ndarray, y: np.ndarray, rtol: float = 1e-6, max_rounds: int = 60,
                          progress: Callable[[int, float, float], None] | None = None) -> Certificate:
    """Exact W1 between point clouds ``x`` (n, d) and ``y`` (m, d) with uniform weights and Euclidean cost,
    never building the n x m matrix (module docstring); stops once the certified gap is at most ``rtol``
    times the value. ``progress(round, upper, lower)`` after each pricing pass."""
    t0 = time.perf_counter()
    mu = y.mean(0)
    x, y = np.ascontiguousarray(x - mu), np.ascontiguousarray(y - mu)  # smaller norms: less rounding
    upper, lower, rounds, pairs, _, _ = _column_generation(x, y, rtol, max_rounds, progress, depth=0)
    return Certificate(upper, lower, rounds, pairs, time.perf_counter() - t0)


def _column_generation(x: np.ndarray, y: np.ndarray, rtol: float, max_rounds: int,
                       progress: Callable[[int, float, float], None] | None, depth: int
                       ) -> tuple[float, float, int, int, np.ndarray, np.ndarray]:
    """``emd_column_generation`` on centred points: (upper, lower, rounds, pairs, u, v), the last duals."""
    n, m = len(x), len(y)
    a, b = np.full(n, 1.0 / n), np.full(m, 1.0 / m)
    pricer = _Pricer(x, y)
    u, v = _first_duals(x, y, rtol, max_rounds, depth)
    _, pool = pricer.run(u, v, keep_all=True, k_row=POOL_ROW, k_col=POOL_COL)
    pairs = np.union1d(pool, _north_west(x, y))
    potentials, upper, lower = None, math.inf, -math.inf
    for rnd in range(1, max_rounds + 1):
        rows, cols = pairs // m, pairs % m
        upper, u, v = _solve_restricted(n, m, rows, cols, np.linalg.norm(x[rows] - y[cols], axis=1),
                                        potentials)
        potentials = (u, v)
        row_min, new = pricer.run(u, v)
        # exact costs of each row's best pair: the c-transform's minimum up to the pricer's rounding bound
        lower = max(lower, float(a @ row_min + b @ v) - pricer.error)
        if progress is not None and depth == 0:
            progress(rnd, upper, lower)
        new = np.setdiff1d(new, pairs, assume_unique=False)
        if upper - lower <= rtol * abs(upper) or len(new) == 0:
            return upper, min(lower, upper), rnd, len(pairs), u, v
        pairs = np.union1d(pairs, new)
    raise SolverError(f"column generation did not certify its value in {max_rounds} rounds "
                      f"(upper {upper:.9g}, lower {lower:.9g})")


def _first_duals(x: np.ndarray, y: np.ndarray, rtol: float, max_rounds: int, depth: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Where the first candidate pairs are looked for. Above ``MULTISCALE_PAIRS``: the optimal duals of the
    same problem on a fixed-seed 1/``SUBSAMPLE`` of each side (solved the same way, to a 10x looser gap),
    lifted to every point by c-transforms (v_j = min over the subsample's x of c_ij - u_i; u_i likewise over
    its y). Below: the duals of the k-means coarse problem."""
    n, m = len(x), len(y)
    if n * m <= MULTISCALE_PAIRS or min(n, m) < 2 * SUBSAMPLE:
        return _coarse_duals(x, y)
    rng = np.random.default_rng(depth)
    sx = np.sort(rng.choice(n, n // SUBSAMPLE, replace=False))
    sy = np.sort(rng.choice(m, m // SUBSAMPLE, replace=False))
    try:
        *_, us, vs = _column_generation(x[sx], y[sy], min(1e-4, 10 * rtol), max_rounds, None, depth + 1)
    except SolverError:  # only a start: the k-means one serves too
        return _coarse_duals(x, y)
    v = _Pricer(y, x[sx]).run(np.zeros(m), us, k_row=1, k_col=1)[0]
    u = _Pricer(x, y[sy]).run(np.zeros(n), vs, k_row=1, k_col=1)[0]
    return u, v


def _solve_restricted(n: int, m: int, rows: np.ndarray, cols: np.ndarray, cost: np.ndarray,
                      potentials: tuple[np.ndarray, np.ndarray] | None
                      ) -> tuple[float, np.ndarray, np.ndarray]:
    """The transport problem restricted to the pairs (rows, cols): its optimal cost and dual potentials
    (u, v).

    OR-tools' min-cost flow (cost scaling) where installed: integer supplies m/g per point of x and demands
    n/g per point of y (g = gcd(n, m)), costs rounded to integers at 1e9 / max cost; the value is the plan's
    exact float cost, and the potentials come from the plan's support tree (u_i + v_j = c_ij on it). Else
    POT's sparse network simplex, warm-started from ``potentials``."""
    try:
        from ortools.graph.python import min_cost_flow
    except ImportError:
        min_cost_flow = None
    if min_cost_flow is None:
        import ot
        import scipy.sparse as sp

        matrix = sp.coo_matrix((cost, (rows, cols)), shape=(n, m))
        _, log = ot.emd(np.full(n, 1.0 / n), np.full(m, 1.0 / m), matrix, numItermax=10**10, log=True,
                        potentials_init=potentials)
        if log.get("result_code") != 1:
            raise SolverError(f"sparse EMD on {len(rows)} pairs stopped: {log.get('warning')}")
        return float(log["cost"]), log["u"], log["v"]
    g = math.gcd(n, m)
    supply, demand = m // g, n // g
    scale = 1e9 / max(float(cost.max()), 1e-300)
    flow = min_cost_flow.SimpleMinCostFlow()
    arcs = flow.add_arcs_with_capacity_and_unit_cost(
        rows.astype(np.int32), (cols + n).astype(np.int32), np.full(len(rows), min(supply, demand), np.int64),
        np.round(cost * scale).astype(np.int64))
    flow.set_nodes_supplies(np.arange(n + m, dtype=np.int32),
                            np.r_[np.full(n, supply), np.full(m, -demand)].astype(np.int64))
    status = flow.solve()
    if status != flow.OPTIMAL:
        raise SolverError(f"min-cost flow on {len(rows)} pairs: {status}")
    f = flow.flows(arcs)
    used = f > 0
    value = float(f[used] @ cost[used]) / (n * supply)
    u, v = _tree_potentials(n, m, rows, cols, cost, used)
    return value, u, v


def _tree_potentials(n: int, m: int, rows: np.ndarray, cols: np.ndarray, cost: np.ndarray,
                     support: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dual potentials of an optimal plan on the restricted pairs: u_i + v_j = c_ij along the plan's support
    (``support``: a mask of the pairs; a forest over the n + m points, one root per component at 0), then one
    offset per component (+ on its x points, - on its y points) so that no restricted pair has a negative
    reduced cost: difference constraints between components, solved as shortest paths."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    nodes = n + m
    sr, sc, scost = rows[support], cols[support], cost[support]
    graph = sp.coo_matrix((np.ones(2 * len(sr)), (np.r_[sr, sc + n], np.r_[sc + n, sr])),
                          shape=(nodes, nodes)).tocsr()
    keys = sr.astype(np.int64) * m + sc
    order_keys = np.argsort(keys)
    keys, by_key = keys[order_keys], scost[order_keys]
    p = [0.0] * nodes
    n_comp, labels = connected_components(graph, directed=False)
    for root in np.unique(labels, return_index=True)[1]:
        order, pred = breadth_first_order(graph, int(root), directed=False, return_predecessors=True)
        child, parent = order[1:], pred[order[1:]]
        i, j = np.where(child < n, child, parent), np.where(child < n, parent, child) - n
        edge_cost = by_key[np.searchsorted(keys, i.astype(np.int64) * m + j)]
        for node, par, c in zip(child.tolist(), parent.tolist(), edge_cost.tolist(), strict=True):
            p[node] = c - p[par]
    pot = np.asarray(p)
    u, v = pot[:n], pot[n:]
    if n_comp > 1:
        # delta_A - delta_B <= c_ij - u_i - v_j for every restricted pair (i in A, j in B): difference
        # constraints, solved by Bellman-Ford from 0 (optimality of the plan excludes negative cycles)
        a_comp, b_comp = labels[rows], labels[cols + n]
        cross = a_comp != b_comp
        src, dst = b_comp[cross], a_comp[cross]
        weight = cost[cross] - u[rows[cross]] - v[cols[cross]]
        delta = np.zeros(n_comp)
        for _ in range(n_comp):
            relaxed = delta.copy()
            np.minimum.at(relaxed, dst, delta[src] + weight)
            if np.array_equal(relaxed, delta):
                break
            delta = relaxed
        u, v = u + delta[labels[:n]], v - delta[labels[n:]]
    return u, v


class _Pricer:
    """One pass over every pair (``harness.metrics.pricing``), float64: per row the minimum of c_ij - v_j (the
    c-transform) and its ``k_row`` best pairs, per column the ``k_col`` best of c_ij - u_i - v_j; the pairs
    whose reduced cost c_ij - u_i - v_j is negative become candidates (all of the best ones with
    ``keep_all``)."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x, self.yt = (np.ascontiguousarray(x, np.float64),
                           np.ascontiguousarray(np.asarray(y, np.float64).T))
        self.xn, self.yn = (self.x * self.x).sum(1), (self.yt * self.yt).sum(0)
        # |fl(d^2) - d^2| <= gamma (|x| + |y|)^2 for d^2 = |x|^2 + |y|^2 - 2 x.y (d + 3 roundings), so
        # |fl(d) - d| <= sqrt of it: the bound on every distance the pass compares
        bound = (math.sqrt(float(self.xn.max())) + math.sqrt(float(self.yn.max()))) ** 2
        self.error = math.sqrt((self.x.shape[1] + 3) * 2.0**-53 * bound)

    def run(self, u: np.ndarray, v: np.ndarray, keep_all: bool = False, k_row: int = 8,
            k_col: int = 2) -> tuple[np.ndarray, np.ndarray]:
        import torch

        from harness.metrics.pricing import price

        n, m = len(self.x), self.yt.shape[1]
        u = np.asarray(u, np.float64)
        row_val, row_idx, col_val, col_idx = price(self.x, self.yt, self.xn, self.yn, u, v, k_row, k_col,
                                                   torch.get_num_threads())
        take = np.ones(row_val.shape, bool) if keep_all else (row_val - u[:, None]) < 0
        rows = np.broadcast_to(np.arange(n)[:, None], row_idx.shape)
        take_col = np.ones(col_val.shape, bool) if keep_all else col_val < 0
        cols = np.broadcast_to(np.arange(m)[None, :], col_idx.shape)
        keys = np.r_[rows[take].astype(np.int64) * m + row_idx[take], col_idx[take_col] * m + cols[take_col]]
        return row_val[:, 0].copy(), np.unique(keys)


def _coarse_duals(x: np.ndarray, y: np.ndarray, per_cluster: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Dual potentials of the transport between k-means centres (about ``per_cluster`` points each, weighted
    by their shares), given to every point of a cluster: where the first candidate pairs are looked for."""
    import ot
    from sklearn.cluster import MiniBatchKMeans

    fits = [MiniBatchKMeans(max(1, min(len(p), len(p) // per_cluster)), n_init=1, random_state=0,
                            batch_size=4096).fit(p) for p in (x, y)]
    weights = [np.bincount(f.labels_, minlength=len(f.cluster_centers_)) / len(f.labels_) for f in fits]
    _, log = ot.emd(*weights, ot.dist(fits[0].cluster_centers_, fits[1].cluster_centers_, metric="euclidean"),
                    numItermax=10**9, log=True)
    return log["u"][fits[0].labels_], log["v"][fits[1].labels_]


def _north_west(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A feasible coupling's pairs (n + m - 1 of them): the north-west corner rule on both sets sorted along
    the first principal axis of ``y``, as keys i * m + j."""
    n, m = len(x), len(y)
    sample = y[np.random.default_rng(0).choice(m, min(m, 5000), replace=False)]
    axis = np.linalg.svd(sample - sample.mean(0), full_matrices=False)[2][0]
    ox, oy = np.argsort(x @ axis, kind="stable"), np.argsort(y @ axis, kind="stable")
    # with masses 1/n and 1/m, row i's mass ends at (i + 1) m and column j's at (j + 1) n (in units 1/(n m))
    ends = np.union1d(np.arange(1, n + 1) * m, np.arange(1, m + 1) * n)
    starts = np.r_[0, ends[:-1]]
    i, j = starts // m, starts // n
    return ox[i].astype(np.int64) * m + oy[j]


@dataclass(frozen=True)
class Estimate:
    """A Wasserstein value: exact (``sd`` 0, one repeat; ``gap`` the certified bound on its error, 0 for a
    dense solve) or the subsample protocol's mean and spread."""

    value: float
    sd: float
    exact: bool
    sample_size: int
    repeats: int
    gap: float = 0.0
    protocol: str = "exact"


def state_wasserstein(x: np.ndarray, y: np.ndarray, sample_size: int = SAMPLE_SIZE, repeats: int = REPEATS,
                      seed: int = 0, protocol: str = "exact") -> Estimate:
    """EMD between point sets ``x`` and ``y`` (rows are points): ``exact`` (dense where the cost matrix fits,
    column generation above) or the ``subsample`` protocol (module docstring; exact when both sets have at
    most ``sample_size`` points)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown state Wasserstein protocol {protocol!r}; valid: {', '.join(PROTOCOLS)}")
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    if len(x) == 0 or len(y) == 0:
        raise ValueError("state_wasserstein needs at least one point on each side")
    if protocol == "exact":
        if len(x) * len(y) <= DENSE_PAIRS:
            return Estimate(wasserstein_points(x, y), 0.0, True, max(len(x), len(y)), 1)
        cert = emd_column_generation(x, y)
        return Estimate(cert.upper, 0.0, True, max(len(x), len(y)), 1, gap=cert.gap)
    if len(x) <= sample_size and len(y) <= sample_size:
        return Estimate(wasserstein_points(x, y), 0.0, True, max(len(x), len(y)), 1, protocol="subsample")
    values = []
    for r in range(repeats):
        rng = np.random.default_rng([seed, r])
        xs = x[rng.choice(len(x), min(sample_size, len(x)), replace=False)]
        ys = y[rng.choice(len(y), min(sample_size, len(y)), replace=False)]
        values.append(wasserstein_points(xs, ys))
    v = np.asarray(values)
    return Estimate(float(v.mean()), float(v.std(ddof=1)) if repeats > 1 else 0.0, False, sample_size,
                    repeats, protocol="subsample")


def windows(episodes: list[np.ndarray] | np.ndarray, window: int) -> np.ndarray:
    """Every run of ``window`` consecutive actions inside an episode, concatenated into one vector."""
    out = []
    for ep in episodes:
        ep = np.asarray(ep, dtype=np.float64).reshape(len(ep), -1)
        if len(ep) >= window:
            w = np.lib.stride_tricks.sliding_window_view(ep, window, axis=0)  # (T - window + 1, d, window)
            out.append(w.transpose(0, 2, 1).reshape(len(w), -1))
    if not out:
        raise ValueError(f"no episode has {window} actions")
    return np.concatenate(out)


def action_window_wasserstein(actions: list[np.ndarray] | np.ndarray,
                              reference: list[np.ndarray] | np.ndarray, window: int,
                              sample_size: int = SAMPLE_SIZE, repeats: int = REPEATS, seed: int = 0,
                              protocol: str = "exact") -> Estimate:
    """EMD between the ``window``-step action windows of two sets of episodes (the aim suite's
    1x / 16x / 32x metric): each window is its actions concatenated in order; ``protocol`` as for
    ``state_wasserstein``."""
    if window < 1:
        raise ValueError(f"window must be at least 1, not {window}")
    return state_wasserstein(windows(actions, window), windows(reference, window), sample_size, repeats, seed,
                             protocol)

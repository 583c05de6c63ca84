import numpy as np
import ot
import pytest

from harness.metrics import (
    action_window_wasserstein,
    density_coverage,
    emd_exact,
    first_task_shares,
    knn_radii,
    levenshtein,
    mean_se,
    mean_tasks,
    state_wasserstein,
    tasks_at_least,
    tasks_wasserstein,
    time_wasserstein,
    wasserstein_points,
)
from harness.metrics.transport import SolverError, windows


def test_wasserstein_of_a_shift_is_the_shift_length():
    x = np.random.default_rng(0).random((200, 2))
    assert wasserstein_points(x, x + np.array([0.3, 0.4])) == pytest.approx(0.5, abs=1e-9)


def test_wasserstein_equals_pot_exact_emd():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(300, 2)), rng.normal(1.0, 2.0, size=(250, 2))
    ref = ot.emd2(np.full(300, 1 / 300), np.full(250, 1 / 250), ot.dist(x, y, metric="euclidean"),
                  numItermax=10_000_000)
    assert wasserstein_points(x, y) == pytest.approx(ref, rel=1e-9)


def test_mean_se():
    m, se = mean_se([1.0, 2.0, 3.0])
    assert m == 2.0 and se == pytest.approx(1.0 / np.sqrt(3))
    assert mean_se([5.0]) == (5.0, 0.0)


# --- density and coverage -------------------------------------------------------------------
@pytest.mark.parametrize("n_real,n_fake,dim", [(40, 30, 2), (300, 200, 5), (1200, 900, 30)])
def test_density_coverage_equals_prdc(n_real, n_fake, dim):
    prdc = pytest.importorskip("prdc")
    rng = np.random.default_rng(n_real)
    real, fake = rng.normal(size=(n_real, dim)), rng.normal(0.2, 1.3, size=(n_fake, dim))
    ref = prdc.compute_prdc(real, fake, nearest_k=10)
    d, c = density_coverage(real, fake, k=10)
    assert d == pytest.approx(ref["density"], abs=1e-12) and c == pytest.approx(ref["coverage"], abs=1e-12)
    assert 0 < d and 0 < c <= 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_density_coverage_equals_prdc_with_ties(seed):
    # integer points on a small grid: many equal distances, duplicated points, fake points on real ones
    prdc = pytest.importorskip("prdc")
    rng = np.random.default_rng(seed)
    real = rng.integers(0, 6, size=(250, 3)).astype(float)
    fake = np.concatenate([real[:60], rng.integers(0, 7, size=(140, 3)).astype(float)])
    ref = prdc.compute_prdc(real, fake, nearest_k=5)
    d, c = density_coverage(real, fake, k=5)
    assert d == pytest.approx(ref["density"], abs=1e-12) and c == pytest.approx(ref["coverage"], abs=1e-12)
    assert 0 < d < 2 and 0 < c < 1  # a case where the strict inequality matters


def test_density_coverage_reuses_given_radii_and_checks_them():
    rng = np.random.default_rng(3)
    real, fake = rng.normal(size=(100, 4)), rng.normal(size=(80, 4))
    assert density_coverage(real, fake, radii=knn_radii(real, 10)) == density_coverage(real, fake)
    with pytest.raises(ValueError, match="radii has 99 entries"):
        density_coverage(real, fake, radii=knn_radii(real, 10)[:99])
    with pytest.raises(ValueError, match="more than 10 real points"):
        knn_radii(real[:10], 10)


# --- state Wasserstein ------------------------------------------------------------------------
def test_state_wasserstein_is_exact_emd_up_to_the_sample_size():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(2000, 30)), rng.normal(0.1, 1.1, size=(1800, 30))
    cost = ot.dist(x, y, metric="euclidean")
    ref, log = ot.emd2(np.full(2000, 1 / 2000), np.full(1800, 1 / 1800), cost, numItermax=50_000_000,
                       log=True)
    assert log["result_code"] == 1
    est = state_wasserstein(x, y)
    assert est.exact and est.sd == 0 and est.value == pytest.approx(ref, rel=1e-9)


def test_state_wasserstein_beyond_the_sample_size_follows_the_seeded_protocol():
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(600, 3)), rng.normal(0.5, 1.0, size=(900, 3))
    est = state_wasserstein(x, y, sample_size=200, repeats=4, seed=7, protocol="subsample")
    assert not est.exact and est.repeats == 4 and est.sd > 0 and est.protocol == "subsample"
    assert est == state_wasserstein(x, y, sample_size=200, repeats=4, seed=7, protocol="subsample")  # seeded
    manual = []
    for r in range(4):
        g = np.random.default_rng([7, r])
        manual.append(wasserstein_points(x[g.choice(600, 200, replace=False)],
                                         y[g.choice(900, 200, replace=False)]))
    assert est.value == pytest.approx(np.mean(manual), rel=1e-12)


def test_an_unconverged_solver_is_retried_then_raises(monkeypatch):
    calls = []

    def stuck(a, b, M, numItermax, log):
        calls.append(numItermax)
        return 0.123, {"result_code": 3, "warning": "numItermax reached before optimality"}

    monkeypatch.setattr(ot, "emd2", stuck)
    with pytest.raises(SolverError, match="did not converge"):
        emd_exact(np.full(2, 0.5), np.full(2, 0.5), np.ones((2, 2)))
    assert len(calls) == 2 and calls[1] == 10 * calls[0]


def test_action_windows_concatenate_consecutive_actions_inside_episodes():
    eps = [np.array([[1.0, 10], [2, 20], [3, 30]]), np.array([[4.0, 40]])]
    np.testing.assert_array_equal(windows(eps, 2), [[1, 10, 2, 20], [2, 20, 3, 30]])
    assert windows(eps, 1).shape == (4, 2)
    shifted = [e + 1.0 for e in eps]
    w = action_window_wasserstein(eps, shifted, window=2)
    assert w.exact and w.value == pytest.approx(2.0)  # each 4-d window moves by (1, 1, 1, 1)
    with pytest.raises(ValueError, match="no episode has 5 actions"):
        windows(eps, 5)


# --- tasks and time ---------------------------------------------------------------------------
def test_levenshtein():
    assert levenshtein(("a", "b", "c"), ("a", "b", "c")) == 0
    assert levenshtein((), ("a", "b")) == 2
    assert levenshtein(("a", "b"), ("b", "a")) == 2
    assert levenshtein(("a", "b", "c", "d"), ("a", "c", "d")) == 1
    assert levenshtein(("a", "x", "c"), ("a", "b", "c")) == 1


def test_tasks_wasserstein_on_hand_made_distributions():
    demos = [("m", "k", "b", "t"), ("k", "m", "b", "t")]
    assert tasks_wasserstein(demos, demos) == 0
    assert tasks_wasserstein([()] * 3, demos) == pytest.approx(4.0)  # nothing done: 4 insertions
    # all rollouts do the first order: half the demonstrations' mass moves at cost 2 (swap)
    assert tasks_wasserstein([("m", "k", "b", "t")] * 4, demos) == pytest.approx(1.0)
    # stopping after 2 tasks of the right order costs 2 for those rollouts
    assert tasks_wasserstein([("m", "k"), ("k", "m", "b", "t")], demos) == pytest.approx(1.0)


def test_time_wasserstein_per_task_count_and_blank_where_undefined():
    demos = [[10, 20, 30, 40], [12, 24, 36, 48]]
    rollouts = [[11, 22], [11]]
    tw = time_wasserstein(rollouts, demos)
    assert tw == {"1": pytest.approx(1.0), "2": pytest.approx(2.0)}  # {11, 11} vs {10, 12}; {22} vs {20, 24}
    same = time_wasserstein(demos, demos)
    assert same == {"1": 0.0, "2": 0.0, "3": 0.0, "4": 0.0, "mean": 0.0}
    late = time_wasserstein([[s + 5 for s in d] for d in demos], demos)
    assert late["mean"] == pytest.approx(5.0)
    assert time_wasserstein([[], []], demos) == {}


def test_task_counts_and_first_task_shares():
    seqs = [("kettle", "microwave"), (), ("microwave",), ("slide cabinet",)]
    assert mean_tasks(seqs) == 1.0 and tasks_at_least(seqs, 1) == 0.75 and tasks_at_least(seqs, 2) == 0.25
    shares = first_task_shares(seqs, ["microwave", "kettle", "bottom burner"])
    assert shares == {"microwave": 0.25, "kettle": 0.25, "bottom burner": 0.0, "other": 0.25, "none": 0.25}


def test_tasks_wasserstein_counts_compares_sequence_count_histograms():
    from scipy.stats import wasserstein_distance

    from harness.metrics import tasks_wasserstein_counts

    orders = [tuple(f"{i}{k}" for k in "abcd") for i in range(25)]
    demos = [o for o in orders for _ in range(4)] * 2  # 25 sequences, 8 each: scaled to 100 rollouts, 4 each
    assert tasks_wasserstein_counts([()] * 100, demos) == 4.0  # nothing completed: the mean count per bin
    assert tasks_wasserstein_counts([o for o in orders for _ in range(4)], demos) == 0.0  # the same histogram
    # everything on one demonstrated sequence: counts (100, 0 x 24) against (4 x 25)
    assert (tasks_wasserstein_counts([orders[0]] * 100, demos)
            == wasserstein_distance([100] + [0] * 24, [4] * 25))
    # a sequence the demonstrations never show is a bin of its own; fewer than 4 tasks count nowhere
    half = [("x", "y", "z", "w")] * 50 + [("a",)] * 50
    expected = wasserstein_distance([50] + [0] * 25, [0] + [4] * 25)
    assert abs(tasks_wasserstein_counts(half, demos) - expected) < 1e-12


def test_tasks_wasserstein_counts_is_zero_when_no_episode_completes_the_tasks():
    from harness.metrics import tasks_wasserstein_counts

    assert tasks_wasserstein_counts([("a",)] * 10, [("a", "b")] * 5) == 0.0


def trajectories(n_traj: int, length: int, d: int, seed: int, shift: float = 0.0) -> np.ndarray:
    """Points along smooth random walks (like rollout states): strongly clustered, not Gaussian."""
    rng = np.random.default_rng(seed)
    steps = (rng.normal(0, 0.05, size=(n_traj, length, d)).cumsum(1)
             + rng.normal(shift, 1.0, size=(n_traj, 1, d)))
    return steps.reshape(-1, d)


@pytest.mark.parametrize(("shift", "sizes"), [(0.0, (600, 2500)), (1.5, (900, 2100)), (0.3, (1000, 1000))])
def test_column_generation_equals_the_dense_exact_emd(shift, sizes):
    from harness.metrics.transport import emd_column_generation

    x = trajectories(sizes[0] // 100, 100, 30, seed=1, shift=shift)
    y = trajectories(sizes[1] // 100, 100, 30, seed=2)
    dense = wasserstein_points(x, y)
    cert = emd_column_generation(x, y)
    # the certificate brackets the dense optimum, and is tight
    assert cert.lower - 1e-12 <= dense <= cert.upper + 1e-12
    assert cert.gap <= 1e-6 * dense + 1e-12
    assert cert.pairs < len(x) * len(y) / 3  # a sparse problem, not the dense one in disguise


@pytest.mark.parametrize("threads", [1, 2])
def test_pricing_pass_keeps_each_rows_and_columns_best_pairs(threads):
    from harness.metrics.pricing import price

    rng = np.random.default_rng(9)
    x, y = rng.normal(size=(300, 7)), rng.normal(size=(2500, 7))  # several row blocks and column tiles
    u, v = rng.normal(0, 0.3, 300), rng.normal(0, 0.3, 2500)
    row_val, row_idx, col_val, col_idx = price(x, np.ascontiguousarray(y.T), (x * x).sum(1), (y * y).sum(1),
                                               u, v, 5, 3, threads)
    c = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    by_row = c - v[None]
    np.testing.assert_array_equal(row_idx, np.argsort(by_row, 1, kind="stable")[:, :5])
    np.testing.assert_allclose(row_val, np.sort(by_row, 1)[:, :5], atol=1e-12)
    by_col = by_row - u[:, None]
    np.testing.assert_array_equal(col_idx, np.argsort(by_col, 0, kind="stable")[:3])
    np.testing.assert_allclose(col_val, np.sort(by_col, 0)[:3], atol=1e-12)


def test_column_generation_from_lifted_subsample_duals_equals_the_dense_exact_emd(monkeypatch):
    from harness.metrics import transport

    x = trajectories(9, 100, 30, seed=7, shift=0.8)
    y = trajectories(21, 100, 30, seed=8)
    calls = []
    first_duals = transport._first_duals
    monkeypatch.setattr(transport, "_first_duals", lambda *a: calls.append(len(a[0])) or first_duals(*a))
    monkeypatch.setattr(transport, "MULTISCALE_PAIRS", 100_000)  # two subsample levels above the k-means one
    cert = transport.emd_column_generation(x, y)
    assert calls == [900, 225, 56]
    dense = wasserstein_points(x, y)
    assert cert.lower - 1e-12 <= dense <= cert.upper + 1e-12 and cert.gap <= 1e-6 * dense


def test_state_wasserstein_is_exact_above_the_dense_size(monkeypatch):
    from harness.metrics import transport

    x, y = trajectories(8, 100, 30, seed=3, shift=0.2), trajectories(30, 100, 30, seed=4)
    dense = transport.state_wasserstein(x, y)
    assert dense.exact and dense.gap == 0 and dense.protocol == "exact"
    monkeypatch.setattr(transport, "DENSE_PAIRS", 1000)  # as if the cost matrix did not fit
    large = transport.state_wasserstein(x, y)
    assert large.exact and 0 <= large.gap <= 1e-6 * large.value
    assert large.value - large.gap - 1e-12 <= dense.value <= large.value + 1e-12
    with pytest.raises(ValueError, match="valid: exact, subsample"):
        transport.state_wasserstein(x, y, protocol="approx")


def test_column_generation_without_ortools_uses_pots_sparse_simplex(monkeypatch):
    import sys

    from harness.metrics.transport import emd_column_generation

    x, y = trajectories(6, 100, 30, seed=5, shift=0.5), trajectories(20, 100, 30, seed=6)
    with_ortools = emd_column_generation(x, y)
    monkeypatch.setitem(sys.modules, "ortools.graph.python", None)  # as if it were not installed
    without = emd_column_generation(x, y)
    dense = wasserstein_points(x, y)
    for cert in (with_ortools, without):
        assert cert.lower - 1e-12 <= dense <= cert.upper + 1e-12 and cert.gap <= 1e-6 * dense

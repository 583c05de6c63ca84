import numpy as np
import ot
import pytest

from harness.metrics import mean_se, wasserstein_points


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

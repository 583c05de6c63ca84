"""Vector observations are standardised per feature; the statistics travel with the checkpoint."""

import numpy as np

from harness.api import Dataset
from harness.registry import METHODS
from harness.specs import Budget

BUDGET = Budget(name="smoke", epochs=3, batch_size=64, lr=1e-3, n_eval=1, n_seeds=1)


def _data(scale, shift):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(512, 2, 3)).astype(np.float32)
    acts = np.tanh(obs[:, -1, :2] + obs[:, 0, 2:]).astype(np.float32)
    obs = obs * np.array(scale, dtype=np.float32) + np.array(shift, dtype=np.float32)
    return Dataset("toy", obs, acts, "fp")


def test_a_change_of_units_gives_the_same_policy():
    cls = METHODS.get("mse")
    a, b = _data([1, 1, 1], [0, 0, 0]), _data([100, 0.01, 3], [5, -2, 1000])
    ma = cls(cls.Config(), (2, 3), 2, "mlp_sieve", seed=0)
    mb = cls(cls.Config(), (2, 3), 2, "mlp_sieve", seed=0)
    ma.fit(a, BUDGET)
    mb.fit(b, BUDGET)
    np.testing.assert_allclose(ma.sample(a.obs[:16]), mb.sample(b.obs[:16]), atol=1e-3)


def test_near_constant_features_are_not_blown_up(tmp_path):
    cls = METHODS.get("mse")
    d = _data([1, 1, 1e-6], [0, 0, 3])
    m = cls(cls.Config(), (2, 3), 2, "mlp_sieve", seed=0)
    m.fit(d, BUDGET)
    assert float(m.obs_std[2]) == 1.0  # below the dataset's obs_min_std (1e-3): centred, not scaled
    assert np.abs(m.scale_obs(__import__("torch").from_numpy(d.obs)).numpy()[..., 2]).max() < 0.01
    bumped = d.obs[:1].copy()
    # a rollout nudges the feature the demonstrations never moved: the input stays small
    bumped[..., 2] += 0.05
    assert np.abs(m.scale_obs(__import__("torch").from_numpy(bumped)).numpy()[..., 2]).max() < 0.06
    m.save(tmp_path / "m.pt")
    again = cls.load(tmp_path / "m.pt")
    np.testing.assert_array_equal(again.sample(d.obs[:4], seed=1), m.sample(d.obs[:4], seed=1))

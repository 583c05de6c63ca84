import numpy as np
import pytest

from envs.gridworld.env import GridWorld, closed_form, one_hot
from harness.job import BoundPolicy
from harness.registry import METHODS, SUITES
from harness.specs import Budget


def test_closed_form_matches_the_papers_appendix():
    c = closed_form(0.0)
    assert c["p_o1_given_right"] == pytest.approx(1.0)
    assert c["p_o1_given_straight"] == pytest.approx(0.9 / 2.9)
    assert c["guided_p_right_o1"] == pytest.approx(0.1)
    # guidance favours the rarely taken right turn more and more
    p = [closed_form(w)["guided_p_right_o1"] for w in (0, 1, 2, 4, 8)]
    assert p == sorted(p) and p[-1] > 0.99


def test_demonstrations_turn_right_one_time_in_ten_at_state_1():
    d = GridWorld(n_episodes=5000).demonstrations()
    at1 = d.obs[:, 1] == 1
    assert at1.sum() == 5000
    assert d.actions[at1, 0].mean() == pytest.approx(0.1, abs=0.015)
    assert (d.actions[~at1] == 0).all()


def test_a_trained_guided_policy_agrees_with_the_closed_form(tmp_path):
    env = GridWorld()
    entry = SUITES.get("gridworld-cfg").grid[0]
    cls = METHODS.get(entry.method)
    m = cls(cls.Config(**dict(entry.overrides)), env.obs_shape, 1, "mlp_sieve", seed=0)
    m.fit(env.demonstrations(), Budget(name="quick", epochs=3, batch_size=256, lr=1e-3))
    for w in (0.0, 2.0, 8.0):
        metrics = env.evaluate(BoundPolicy(m, {"w": w}), 20000, 0, tmp_path)
        assert metrics["abs_error"] < 0.05, (w, metrics)
    assert np.asarray(m.sample(one_hot(0)[None], n=100, seed=0)).round().max() == 0  # straight elsewhere

"""Every registered environment: deterministic demonstrations of the declared shapes."""

import numpy as np
import pytest

from harness.registry import ENVS


@pytest.mark.parametrize("name", ENVS.names())
def test_demonstrations_are_deterministic_and_shaped(name):
    env = ENVS.get(name)()
    a, b = env.demonstrations(), env.demonstrations()
    assert a.fingerprint == b.fingerprint and len(a) > 0
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.obs.shape[1:] == tuple(env.obs_shape)
    assert a.actions.shape[1:] == (env.action_dim,)
    assert (a.actions >= env.action_low).all() and (a.actions <= env.action_high).all()

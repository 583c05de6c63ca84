"""Every registered environment: deterministic demonstrations of the declared shapes."""

import inspect
from pathlib import Path

import numpy as np
import pytest

from harness.registry import ENVS
from harness.specs import NO_OPTIONS, RunOptions


@pytest.mark.parametrize("name", ENVS.names())
def test_demonstrations_are_deterministic_and_shaped(name):
    env = ENVS.get(name)()
    a, b = env.demonstrations(), env.demonstrations()
    assert a.fingerprint == b.fingerprint and len(a) > 0
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.obs.shape[1:] == tuple(env.obs_shape)
    assert a.actions.shape[1:] == (env.action_dim,)
    assert (a.actions >= env.action_low).all() and (a.actions <= env.action_high).all()


@pytest.mark.parametrize("name", ENVS.names())
def test_validation_demonstrations_are_held_out_and_shaped_like_the_training_ones(name):
    env = ENVS.get(name)()
    val = env.validation()
    if val is None:
        # an imported set has no held-out part; the timing env's data is random (nothing to learn)
        assert name in ("kitchen-real-v0", "timing-kitchen-v0")
        return
    train = env.demonstrations()
    assert len(val) > 0 and val.fingerprint != train.fingerprint
    assert val.obs.shape[1:] == train.obs.shape[1:] and val.actions.shape[1:] == train.actions.shape[1:]
    assert env.validation().fingerprint == val.fingerprint


@pytest.mark.parametrize("name", ENVS.names())
def test_the_evaluation_takes_the_run_options(name):
    """``harness run`` passes its options to every evaluation (``harness.job``): each env's ``evaluate``,
    ``evaluate_curve`` and ``eval_protocol`` take them."""
    cls = ENVS.get(name)
    for fn in (cls.evaluate, cls.evaluate_curve):
        inspect.signature(fn).bind(None, None, 1, 0, Path("."), NO_OPTIONS)
    assert isinstance(cls().eval_protocol(NO_OPTIONS), str)
    assert cls().eval_protocol(RunOptions(realtime=True)) == cls().eval_protocol(RunOptions(realtime=True))

"""Behaviour on 2-D toys where the answer is known.

The symmetric toy: under observation A half the actions are near (-1, -1) and half near
(1, 1); under B, near (-1, 1) and (1, -1). The shared-mode toy (for guidance): under A,
(-1, -1) or (1, 1); under B, (-1, -1) or (1, -1): the mode (1, 1) is specific to A.
"""

import numpy as np
import pytest

from harness.api import Dataset
from harness.registry import METHODS
from harness.specs import Budget

SHARED, ONLY_A = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
RADIUS = 0.45
OBS_A, OBS_B = np.array([[1.0, 0.0]], np.float32), np.array([[0.0, 1.0]], np.float32)
BUDGET = Budget(name="smoke", epochs=100, batch_size=128, lr=3e-3, max_steps=1500)
MODES = {"symmetric": (SHARED, ONLY_A, np.array([-1.0, 1.0]), np.array([1.0, -1.0])),
         "shared": (SHARED, ONLY_A, SHARED, np.array([1.0, -1.0]))}


def toy_data(kind: str = "symmetric", n: int = 4000, seed: int = 0) -> Dataset:
    a1, a2, b1, b2 = MODES[kind]
    rng = np.random.default_rng(seed)
    is_a = rng.random(n) < 0.5
    first = rng.random(n) < 0.5
    centre = np.where(is_a[:, None], np.where(first[:, None], a1, a2), np.where(first[:, None], b1, b2))
    actions = (centre + 0.08 * rng.normal(size=(n, 2))).astype(np.float32)
    obs = np.where(is_a[:, None], OBS_A, OBS_B).astype(np.float32)
    return Dataset(f"bimodal-{kind}", obs, actions, kind)


_trained: dict[str, object] = {}


def trained(name: str, kind: str = "symmetric", **config):
    key = f"{name}{kind}{sorted(config.items())}"
    if key not in _trained:
        cls = METHODS.get(name)
        m = cls(cls.Config(**config), (2,), 2, "mlp_sieve", seed=0)
        m.fit(toy_data(kind), BUDGET)
        _trained[key] = m
    return _trained[key]


def near(a: np.ndarray, centre: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - centre, axis=-1) < RADIUS


def shares(a: np.ndarray) -> tuple[float, float, float]:
    """(near (-1, -1), near (1, 1): the two modes of A, elsewhere)."""
    s, o = near(a, SHARED).mean(), near(a, ONLY_A).mean()
    return float(s), float(o), float(1 - s - o)


def sample_a(method, n: int = 400, **sampler) -> np.ndarray:
    return method.sample(OBS_A, n=n, seed=1, sampler=sampler or None)[0]


pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.mark.parametrize(("variant", "sampler"), [
    ("diffusion_bc", {}), ("diffusion_x", {}), ("diffusion_kde", {}), ("diffusion_bc", {"steps": 10}),
    ("diffusion_bc", {"scheme": "ddim", "steps": 10}), ("diffusion_bc", {"scheme": "ddim", "steps": 5})])
def test_diffusion_samplers_recover_both_modes(variant, sampler):
    model = trained("diffusion_bc").as_variant(METHODS.get(variant))
    shared, own, elsewhere = shares(sample_a(model, n=200 if variant == "diffusion_kde" else 400, **sampler))
    assert 0.3 <= shared <= 0.7 and 0.3 <= own <= 0.7, (shared, own)
    assert elsewhere < 0.1


@pytest.mark.parametrize("steps", [5, 10])
def test_flow_matching_recovers_both_modes_with_few_euler_steps(steps):
    shared, own, elsewhere = shares(sample_a(trained("flow_matching"), steps=steps))
    assert 0.3 <= shared <= 0.7 and 0.3 <= own <= 0.7, (shared, own)
    assert elsewhere < 0.1


def test_one_euler_step_of_flow_matching_is_the_conditional_mean():
    """One step from pure noise lands on E[a | o] (here between the modes): why few-step flows need a few."""
    a = sample_a(trained("flow_matching"), steps=1)
    np.testing.assert_allclose(a.mean(0), 0.0, atol=0.25)
    assert shares(a)[2] > 0.5


def test_extra_steps_and_kde_put_fewer_samples_outside_the_modes():
    base = trained("diffusion_bc")
    outside = {}
    for variant in ("diffusion_bc", "diffusion_x", "diffusion_kde"):
        a = sample_a(base.as_variant(METHODS.get(variant)), n=300)
        # outside the core of a mode: farther than 2 standard deviations of the data's noise
        outside[variant] = float(1 - (np.linalg.norm(a - SHARED, axis=-1) < 0.16).mean()
                                 - (np.linalg.norm(a - ONLY_A, axis=-1) < 0.16).mean())
    assert outside["diffusion_x"] < outside["diffusion_bc"], outside
    assert outside["diffusion_kde"] < outside["diffusion_bc"], outside


def test_mse_predicts_the_midpoint():
    a = sample_a(trained("mse"), n=5)
    np.testing.assert_allclose(a, np.zeros_like(a), atol=0.2)
    assert np.ptp(a, axis=0).max() == 0  # a point estimate: every sample the same


def test_mean_var_spreads_over_the_gap():
    a = sample_a(trained("mean_var"))
    _, _, elsewhere = shares(a)
    assert elsewhere > 0.3
    np.testing.assert_allclose(a.mean(0), 0.0, atol=0.25)


def test_discretised_reproduces_the_marginals_and_also_uncoordinated_combinations():
    a = sample_a(trained("discretised"))
    # each marginal is bimodal at -1 and 1, as in the data
    for d in range(2):
        assert 0.3 < (a[:, d] < 0).mean() < 0.7
    # but dimensions are independent: the off-diagonal corners (never in the data for A) appear
    off = near(a, np.array([1.0, -1.0])) | near(a, np.array([-1.0, 1.0]))
    assert off.mean() > 0.2


def test_kmeans_places_only_cluster_centres():
    m = trained("kmeans", n_clusters=8)
    a = sample_a(m)
    centres = (m.extra_state["centres"] * m.act_std + m.act_mean).numpy()
    d = np.linalg.norm(a[:, None] - centres[None], axis=-1).min(axis=1)
    assert d.max() < 1e-5
    assert len(np.unique(a.round(5), axis=0)) <= 8


def test_cfg_with_a_large_weight_favours_the_observation_specific_mode():
    m = trained("diffusion_cfg", kind="shared")
    _, own_w0, _ = shares(sample_a(m, n=2000, w=0.0))
    _, own_w8, _ = shares(sample_a(m, n=2000, w=8.0))
    assert own_w8 > own_w0 + 0.05, (own_w0, own_w8)


def test_cfg_at_w0_equals_the_plain_conditional_sampler():
    from methods.diffusion import DiffusionBC

    m = trained("diffusion_cfg", kind="shared")
    guided = m.sample(OBS_A, n=50, seed=3, sampler={"w": 0.0})
    plain = m.as_variant(DiffusionBC).sample(OBS_A, n=50, seed=3)
    # the same draws; the plain sampler runs as one ONNX Runtime graph, CFG's eagerly: float rounding apart
    np.testing.assert_allclose(guided, plain, atol=1e-5, rtol=0)

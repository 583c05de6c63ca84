import numpy as np

from envs.claw.env import SCENES, ClawEnv, render, sample_valid, toy_index
from envs.claw.toys import Crescent, Cross, Ring, Star


def test_toys_are_non_convex():
    # a point on the segment between two points of the toy that the toy does not contain
    ring = Ring(0.5, 0.5, 0.2, 0.1)
    assert ring.contains(np.array([0.35, 0.65]), np.array([0.5, 0.5])).all()
    assert not ring.contains(np.array(0.5), np.array(0.5))
    cres = Crescent(0.5, 0.5, 0.2, 0.1, 0.0, 0.12)
    assert (cres.contains(np.array([0.5]), np.array([0.68]))[0]
            and cres.contains(np.array([0.5]), np.array([0.32]))[0])
    assert not cres.contains(np.array(0.5), np.array(0.5))
    cross = Cross(0.5, 0.5, 0.2, 0.05)
    assert cross.contains(np.array([0.68, 0.5]), np.array([0.5, 0.68])).all()
    assert not cross.contains(np.array(0.59), np.array(0.59))
    star = Star(0.5, 0.5, 0.3, k=5, depth=0.5, rot=0.0)
    tips = np.array([0.0, 2 * np.pi / 5])
    x, y = 0.5 + 0.29 * np.cos(tips), 0.5 + 0.29 * np.sin(tips)
    assert star.contains(x, y).all()
    assert not star.contains(np.array(x.mean()), np.array(y.mean()))


def test_seven_scenes_with_one_to_three_toys():
    assert len(SCENES) == 7
    assert all(1 <= len(s) <= 3 for s in SCENES)
    assert any(len(s) == 3 for s in SCENES) and any(len(s) == 1 for s in SCENES)


def test_true_samples_are_valid_and_the_mean_of_multi_toy_images_is_not():
    rng = np.random.default_rng(0)
    for scene in SCENES:
        pts = sample_valid(scene, 2000, rng)
        assert (toy_index(scene, pts) >= 0).all()
        if len(scene) > 1:  # averaging between toys misses: why mse fails here
            assert toy_index(scene, pts.mean(0, keepdims=True))[0] == -1


def test_demonstrations_are_deterministic_and_uniform_over_the_valid_region():
    env = ClawEnv(n_demos=4000)
    a, b = env.demonstrations(), env.demonstrations()
    assert a.fingerprint == b.fingerprint
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.obs.shape == (4000, 3, 32, 32) and a.obs.dtype == np.uint8
    assert a.actions.shape == (4000, 2)
    # images are chosen uniformly
    which = np.array([np.flatnonzero((env.images == o).all(axis=(1, 2, 3)))[0] for o in a.obs[:700]])
    counts = np.bincount(which, minlength=7)
    assert counts.min() > 60
    # within an image, each toy's share matches its area (Monte Carlo estimate)
    scene = SCENES[2]
    grid = np.random.default_rng(1).random((400_000, 2))
    hit = toy_index(scene, grid)
    area_share = np.array([(hit == t).sum() for t in range(3)]) / (hit >= 0).sum()
    pts = env.true_samples(2, 20_000, seed=3)
    sample_share = np.bincount(toy_index(scene, pts), minlength=3) / len(pts)
    np.testing.assert_allclose(sample_share, area_share, atol=0.02)


def test_rendering_is_deterministic_and_shows_the_toys():
    img = render(SCENES[1])
    np.testing.assert_array_equal(img, render(SCENES[1]))
    assert img.shape == (32, 32, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 3

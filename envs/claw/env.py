"""The claw game: 7 fixed top-down images of toys, a 2-D grab action in the unit square.

A grab succeeds when the point lies inside a toy's outline. Demonstrations pick one
image uniformly, then a point uniformly over the union of its toys (the true
p(a|o)), as in the paper's appendix. Images are rendered from the toy outlines,
so nothing is downloaded and every run sees identical pixels.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from envs.claw.toys import TOY_COLOURS, Crescent, Cross, LShape, Ring, Star, Toy
from harness.api import NO_OPTIONS, Dataset, Env, Policy, RunOptions, fingerprint
from harness.registry import ENVS

GENERATOR_VERSION = "claw-1"

#: Seven scenes of one to three toys, placed so that the toys of a scene are well apart
#: (the average of two valid grabs is then not a valid grab).
SCENES: tuple[tuple[Toy, ...], ...] = (
    (Star(0.5, 0.5, 0.34, k=5, depth=0.25, rot=np.pi / 2),),
    (Crescent(0.26, 0.5, 0.24, 0.14, 0.0, 0.12), Cross(0.76, 0.5, 0.22, 0.1)),
    (Star(0.25, 0.75, 0.23, k=4, depth=0.2), Ring(0.74, 0.26, 0.23, 0.06),
     Cross(0.78, 0.78, 0.19, 0.09, rot=0.4)),
    (Ring(0.27, 0.3, 0.24, 0.06), Star(0.72, 0.7, 0.26, k=6, depth=0.15)),
    (LShape(0.06, 0.5, 0.4, 0.18), Crescent(0.66, 0.28, 0.25, -0.14, 0.09, 0.12)),
    (Star(0.22, 0.22, 0.22, k=5, depth=0.2, rot=0.3), Star(0.78, 0.78, 0.22, k=5, depth=0.2, rot=1.0)),
    (Cross(0.22, 0.25, 0.19, 0.09, rot=0.3), Crescent(0.78, 0.3, 0.22, 0.0, 0.12, 0.11),
     Ring(0.5, 0.77, 0.22, 0.06)),
)

IMAGE_SIZE = 32
BACKGROUND = (235, 232, 222)


def toy_index(scene: tuple[Toy, ...], actions: np.ndarray) -> np.ndarray:
    """For each action (x, y), the index of the toy it grabs, or -1 for a miss."""
    actions = np.asarray(actions, dtype=np.float64)
    x, y = actions[..., 0], actions[..., 1]
    out = np.full(x.shape, -1, dtype=np.int64)
    for i, toy in enumerate(scene):
        hit = toy.contains(x, y) & (out < 0)
        out[hit] = i
    return out


def render(scene: tuple[Toy, ...], size: int = IMAGE_SIZE, supersample: int = 4) -> np.ndarray:
    """An RGB uint8 image (size, size, 3), row 0 at the top (y = 1), antialiased."""
    n = size * supersample
    centres = (np.arange(n) + 0.5) / n
    x, y = np.meshgrid(centres, centres[::-1])
    img = np.empty((n, n, 3), dtype=np.float64)
    img[:] = BACKGROUND
    for toy in scene:
        img[toy.contains(x, y)] = TOY_COLOURS[type(toy)]
    img = img.reshape(size, supersample, size, supersample, 3).mean(axis=(1, 3))
    return np.round(img).astype(np.uint8)


def sample_valid(scene: tuple[Toy, ...], n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform over the union of the scene's toys (rejection sampling)."""
    out = np.empty((0, 2))
    while len(out) < n:
        cand = rng.random((max(4 * (n - len(out)), 256), 2))
        out = np.concatenate([out, cand[toy_index(scene, cand) >= 0]])
    return out[:n]


@ENVS.register("claw-v0")
class ClawEnv(Env):
    """Single-step claw game: observe one of 7 images (3x32x32 uint8), act with (x, y) in [0, 1]^2."""

    obs_shape = (3, IMAGE_SIZE, IMAGE_SIZE)
    action_dim = 2
    action_low = np.zeros(2)
    action_high = np.ones(2)
    #: a toy counts as covered when it receives at least this share of an image's samples
    coverage_threshold = 0.05
    #: resolution of the energy landscapes saved for energy-based methods
    energy_grid = 64

    def __init__(self, n_demos: int = 20000, seed: int = 0) -> None:
        self.scenes = SCENES
        self.n_demos = n_demos
        self.seed = seed
        self.images = np.stack([render(s).transpose(2, 0, 1) for s in self.scenes])  # (7, 3, H, W)

    def demonstrations(self) -> Dataset:
        return self._sample(self.n_demos, np.random.default_rng(self.seed), f"claw-synthetic-{self.n_demos}")

    def validation(self) -> Dataset:
        """A tenth as many held-out demonstrations, from another stream of the same seed."""
        n = max(self.n_demos // 10, 1)
        return self._sample(n, np.random.default_rng([self.seed, 1]), f"claw-synthetic-validation-{n}")

    def _sample(self, n: int, rng: np.random.Generator, name: str) -> Dataset:
        which = rng.integers(len(self.scenes), size=n)
        actions = np.empty((n, 2))
        for i, scene in enumerate(self.scenes):
            idx = np.flatnonzero(which == i)
            actions[idx] = sample_valid(scene, len(idx), rng)
        obs = self.images[which]
        actions = actions.astype(np.float32)
        return Dataset(name, obs, actions, fingerprint(obs, actions, salt=GENERATOR_VERSION))

    def true_samples(self, image: int, n: int, seed: int) -> np.ndarray:
        return sample_valid(self.scenes[image], n, np.random.default_rng([seed, image]))

    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        from harness.metrics import wasserstein_points

        metrics: dict[str, float] = {}
        samples, truths = [], []
        for i, scene in enumerate(self.scenes):
            a = np.asarray(policy.sample(self.images[i : i + 1], n=n_eval, seed=seed * 1000 + i))[0]
            true = self.true_samples(i, n_eval, seed=10_000 + seed)
            hit = toy_index(scene, a)
            share_per_toy = np.array([(hit == t).mean() for t in range(len(scene))])
            metrics[f"img{i}/valid_share"] = float((hit >= 0).mean())
            metrics[f"img{i}/mode_coverage"] = float((share_per_toy >= self.coverage_threshold).mean())
            metrics[f"img{i}/wasserstein"] = wasserstein_points(a, true)
            samples.append(a)
            truths.append(true)
        for name in ("valid_share", "mode_coverage", "wasserstein"):
            metrics[name] = float(np.mean([metrics[f"img{i}/{name}"] for i in range(len(self.scenes))]))
        artifact_dir.mkdir(parents=True, exist_ok=True)
        extra = {}
        energy = policy.energy
        if energy is not None:  # the learnt energy over the action square, for landscape figures
            ticks = (np.arange(self.energy_grid) + 0.5) / self.energy_grid
            gx, gy = np.meshgrid(ticks, ticks)
            grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
            extra["energy"] = np.stack([
                energy(self.images[i : i + 1], grid[None])[0].reshape(self.energy_grid, self.energy_grid)
                for i in range(len(self.scenes))])
        np.savez_compressed(artifact_dir / "claw_samples.npz", samples=np.stack(samples),
                            true=np.stack(truths), images=self.images, **extra)
        (artifact_dir / "claw_scenes.json").write_text(json.dumps(
            [[type(t).__name__ for t in s] for s in self.scenes]))
        return metrics

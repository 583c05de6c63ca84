"""The didactic grid world of the paper's appendix ('Classifier-Free Guidance Analysis').

Four states, observed as one-hot vectors. An episode starts in state 0 and lasts two
steps: state 0 -> state 1, then a decision: straight (to state 3) or turn right (to
state 2, with probability 0.1 in the demonstrations). Every other state goes straight.
Actions are one number: -1 turn left, 0 straight, +1 turn right; a sampled action
counts as the nearest of these.

Bayes' rule on the demonstrations gives p(o1 | right) = 1 and p(o1 | straight) = 0.9/2.9;
classifier-free guidance with weight w tilts the policy at state 1 to
p_w(a | o1) proportional to p(a | o1)^(1+w) / p(a)^w, computed here in closed form beside
the guided policy of a model trained on the data.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from harness.api import NO_OPTIONS, Dataset, Env, Policy, RunOptions, fingerprint
from harness.registry import ENVS

LEFT, STRAIGHT, RIGHT = -1.0, 0.0, 1.0
P_RIGHT = 0.1
GENERATOR_VERSION = "gridworld-1"


def closed_form(w: float, p_right: float = P_RIGHT) -> dict[str, float]:
    """Exact quantities of the paper's appendix for the guidance weight w."""
    p_obs = np.array([1 / 3, 1 / 3, p_right / 3, (1 - p_right) / 3])  # visits of states 0..3
    p_right_marg = p_obs[1] * p_right
    p_straight_marg = p_obs[0] + p_obs[1] * (1 - p_right) + p_obs[2] + p_obs[3]
    o1_given_right = p_right * p_obs[1] / p_right_marg
    o1_given_straight = (1 - p_right) * p_obs[1] / p_straight_marg
    # p_w(a|o1) ~ p(a|o1) p(o1|a)^w  (the same as p(a|o1)^(1+w) / p(a)^w up to a constant)
    right = p_right * o1_given_right**w
    straight = (1 - p_right) * o1_given_straight**w
    return {"p_o1_given_right": float(o1_given_right), "p_o1_given_straight": float(o1_given_straight),
            "guided_p_right_o1": float(right / (right + straight))}


def one_hot(state: int) -> np.ndarray:
    return np.eye(4, dtype=np.float32)[state]


@ENVS.register("gridworld-v0")
class GridWorld(Env):
    """Four states, two steps, one decision at state 1 (right with probability 0.1)."""

    obs_shape = (4,)
    action_dim = 1
    action_low = np.array([-1.0])
    action_high = np.array([1.0])

    def __init__(self, n_episodes: int = 20000, seed: int = 0) -> None:
        self.n_episodes = n_episodes
        self.seed = seed

    def demonstrations(self) -> Dataset:
        return self._episodes(self.n_episodes, np.random.default_rng(self.seed),
                              f"gridworld-{self.n_episodes}")

    def validation(self) -> Dataset:
        """A tenth as many held-out episodes, from another stream of the same seed."""
        n = max(self.n_episodes // 10, 1)
        return self._episodes(n, np.random.default_rng([self.seed, 1]), f"gridworld-validation-{n}")

    def _episodes(self, n: int, rng: np.random.Generator, name: str) -> Dataset:
        right = rng.random(n) < P_RIGHT
        states = np.stack([np.zeros(n, int), np.ones(n, int), np.where(right, 2, 3)], axis=1).ravel()
        actions = np.stack([np.full(n, STRAIGHT), np.where(right, RIGHT, STRAIGHT), np.full(n, STRAIGHT)],
                           axis=1).ravel()
        obs = np.eye(4, dtype=np.float32)[states]
        acts = actions.astype(np.float32)[:, None]
        return Dataset(name, obs, acts, fingerprint(obs, acts, salt=GENERATOR_VERSION))

    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        a = np.asarray(policy.sample(one_hot(1)[None], n=n_eval, seed=seed))[0, :, 0]
        nearest = np.array([LEFT, STRAIGHT, RIGHT])[np.abs(a[:, None] - [[LEFT, STRAIGHT, RIGHT]]).argmin(1)]
        w = float(policy.options.get("w", 0.0))
        exact = closed_form(w)
        metrics = {"learnt_p_right_o1": float((nearest == RIGHT).mean()),
                   "learnt_p_left_o1": float((nearest == LEFT).mean()), "w": w, **exact}
        metrics["abs_error"] = abs(metrics["learnt_p_right_o1"] - exact["guided_p_right_o1"])
        artifact_dir.mkdir(parents=True, exist_ok=True)
        (artifact_dir / "gridworld.json").write_text(json.dumps(metrics, indent=1))
        return metrics

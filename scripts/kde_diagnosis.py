"""Where Diffusion-KDE's picks go in its own rollouts: at states a kitchen run visited, draw Diffusion BC's
samples (the model both share) and compare the KDE's pick with a plain sample, at several kernel widths.

    .venv/bin/python scripts/kde_diagnosis.py MODEL.pt ROLLOUTS.npz [--states 400] [--samples 100] [--seed 0]

MODEL.pt: a diffusion_bc checkpoint (a run's ``model.pt`` artifact); ROLLOUTS.npz: a kitchen run's
``rollouts.npz`` artifact (states of every rollout step). Prints, per kernel width, the mean absolute action
(the env's units) of the pick and of a plain sample, and how far each lies from the samples' mean.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from envs.kitchen.env import history_windows
from harness.device import worker_threads
from methods.diffusion import DiffusionBC, kde_select


def diagnose(model: DiffusionBC, states: np.ndarray, n_states: int, samples: int, widths: list[float],
             seed: int = 0) -> dict:
    """At ``n_states`` states drawn (seeded) from rollout states (rollouts, steps + 1, 30): ``samples`` of the
    model's actions each (env units), a plain one (the first), their mean, and per kernel width the KDE's pick
    (the sample of highest Gaussian-KDE density in the model's scaled actions, as Diffusion-KDE picks)."""
    n_roll, steps = states.shape[0], states.shape[1] - 1
    windows = history_windows(states[:, :steps].reshape(-1, states.shape[2]), np.full(n_roll, steps),
                              model.obs_shape[0])
    rng = np.random.default_rng(seed)
    at = np.sort(rng.choice(len(windows), min(n_states, len(windows)), replace=False))
    a = model.sample(windows[at].astype(np.float32), n=samples, seed=seed)  # (S, K, 9), env units
    offset, scale = model.act_mean.numpy(), model.act_std.numpy()
    scaled = torch.from_numpy(((a - offset) / scale).astype(np.float32))
    picks = {w: kde_select(scaled, w).numpy() * scale + offset for w in widths}
    return {"rollouts": n_roll, "samples": a, "plain": a[:, 0], "mean": a.mean(1), "picks": picks}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model")
    p.add_argument("rollouts")
    p.add_argument("--states", type=int, default=400, help="visited states to look at (default 400)")
    p.add_argument("--samples", type=int, default=100, help="diffusion samples per state (default 100)")
    p.add_argument("--widths", default="0.05,0.1,0.2,0.4",
                   help="KDE widths, in the model's scaled actions (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    worker_threads(1)
    model = DiffusionBC.load(args.model)
    d = diagnose(model, np.load(args.rollouts)["states"], args.states, args.samples,
                 [float(x) for x in args.widths.split(",")], args.seed)
    plain, mean = d["plain"], d["mean"]
    print(f"{len(plain)} states of {d['rollouts']} rollouts, {args.samples} samples each")
    print(f"plain sample: mean |a| {np.abs(plain).mean():.3f}, distance to the samples' mean "
          f"{np.linalg.norm(plain - mean, axis=1).mean():.3f}; the samples' mean: mean |a| "
          f"{np.abs(mean).mean():.3f}")
    for w, chosen in d["picks"].items():
        print(f"KDE width {w}: pick mean |a| {np.abs(chosen).mean():.3f}, distance to the samples' mean "
              f"{np.linalg.norm(chosen - mean, axis=1).mean():.3f}")


if __name__ == "__main__":
    main()

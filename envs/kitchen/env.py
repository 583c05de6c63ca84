"""The Franka kitchen env ``kitchen-v0``: FrankaKitchen-v1 with all 7 tasks, 280-step episodes.

Observations are the paper's 30-d state with a history of ``history`` steps (default 2: shape
(2, 30)); actions are the env's 9-d joint velocities in [-1, 1]. Training pairs are the
demonstrations' (history window, action) at every step; the first window of a demonstration
repeats its initial state, as rollouts do.

Evaluation rolls out ``n_eval`` episodes (rollout ``i`` resets with seed 1_000_000 + i) with
one policy call per step for the whole batch, and records, per rollout, the ordered tasks it
completed and the step of each. Artifacts: ``rollouts.json`` (completions per rollout) and
``rollouts.npz`` (states, actions). The run's metrics are ``envs.kitchen.scoring.score`` of
the rollouts against the demonstrations (tasks, time and state Wasserstein, density, coverage), the
rollouts' action statistics (``envs.kitchen.scoring.rollout_actions``) and the open-loop diagnosis of the
model on held-out demonstration windows (``envs.kitchen.openloop``).

Demonstrations: ``kitchen-v0`` uses the scripted set ``kitchen-scripted`` (built and cached by
``harness data kitchen``; ``HARNESS_KITCHEN_DEMOS`` sets another count, for quick checks);
``kitchen-real-v0`` uses the set imported by ``harness data kitchen --import PATH``;
``kitchen-dart-v0`` the scripted set made with DART noise (``DART_NOISE`` on every executed action,
the clean action recorded). Held-out validation demonstrations (scripted
ones from generator seed ``VALIDATION_SEED``, a tenth of the training count, never trained on, clean) give the
validation loss of every scripted-kitchen training run.
MuJoCo is imported only when a simulator is made.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from envs.kitchen import dataset as kd
from envs.kitchen.openloop import OpenLoop, diagnose
from envs.kitchen.scoring import (
    EXACT_FLAG,
    SUBSAMPLE,
    SUBSAMPLE_DEMOS,
    SUBSAMPLE_DRAWS,
    first_steps,
    reference,
    rollout_actions,
    rollout_states,
    score,
    scored_draws,
    state_w_metrics,
)
from envs.kitchen.tasks import ACTION_DIM, EPISODE_STEPS, STATE_DIM, TASKS
from harness.api import NO_OPTIONS, Dataset, Env, Policy, Rescorable, RunOptions, ScoringCost
from harness.registry import ENVS

#: how rollouts step their batch: 0 = in-process, N > 1 = N worker processes (default: see rollout_workers)
ROLLOUT_WORKERS_ENV = "HARNESS_KITCHEN_ROLLOUT_WORKERS"
#: held-out demonstrations for the validation loss: a tenth of the training set's count (57 for 566, at
#: least 2), from another generator seed
VALIDATION_SEED = 1


def validation_demos(n_train: int) -> int:
    return max(2, round(n_train / 10))
#: features (rad, m, quaternion parts) that move less than this over the demonstrations are centred, not
#: scaled: with the general floor of 1e-3 an unused knob or the hinge door turned a small bump in a rollout
#: into |z| of 10-100 (docs/suites/kitchen.md, "Observation scaling")
OBS_MIN_STD = 1e-2
#: kitchen-dart-v0: the deviation of the noise on every executed action (action units): larger noise shakes
#: the grasp loose and most attempts fail (docs/suites/kitchen.md, "DART")
DART_NOISE = 0.05


def state_w_protocol() -> str:
    """The state Wasserstein protocol of a final evaluation: ``HARNESS_STATE_W`` (exact or subsample), by
    default the subsample protocol: the exact value at the full size (column generation) took more than 20
    minutes here, so it is computed off the grid's path, from the stored rollouts, by ``harness rescore``."""
    from harness.metrics.transport import PROTOCOLS

    protocol = os.environ.get("HARNESS_STATE_W", "subsample")
    if protocol not in PROTOCOLS:
        raise ValueError(f"HARNESS_STATE_W={protocol!r}; valid: {', '.join(PROTOCOLS)}")
    return protocol


def rollout_workers() -> int:
    """Worker processes for a job's rollouts: ``$HARNESS_KITCHEN_ROLLOUT_WORKERS``, else the cores the job
    owns.

    A job owns ``cores / grid workers`` torch threads. With one core (a grid running a job per
    core) the slots step in-process; a job alone on the machine steps them in that many
    processes, the faster of the two on 2 cores (docs/benchmarks.md).
    """
    import torch

    value = os.environ.get(ROLLOUT_WORKERS_ENV, "")
    if value:
        return int(value)
    threads = torch.get_num_threads()
    return threads if threads > 1 else 0


def history_windows(states: np.ndarray, lengths: np.ndarray, history: int) -> np.ndarray:
    """(T, history, d) windows ending at each step; before an episode's start its first state repeats."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    first = np.repeat(starts, lengths)  # each step's episode start
    idx = np.arange(len(states))[:, None] - np.arange(history - 1, -1, -1)[None, :]
    return states[np.maximum(idx, first[:, None])]


@ENVS.register("kitchen-v0")
class KitchenEnv(Env):
    """Franka kitchen (MuJoCo): 7 tasks, 30-d state with history 2, 9-d joint-velocity actions, 280 steps."""

    history = 2
    obs_shape = (history, STATE_DIM)
    action_dim = ACTION_DIM
    action_low = -np.ones(ACTION_DIM)
    action_high = np.ones(ACTION_DIM)
    data_builder = kd.KitchenDataBuilder
    #: the exact state Wasserstein, from a run's stored rollouts (``harness rescore``)
    rescorable = Rescorable("rollouts.npz", EXACT_FLAG, SUBSAMPLE)
    #: noise on the demonstrator's executed actions (DART); 0: none
    dart = 0.0

    def __init__(self) -> None:
        self._data: kd.KitchenData | None = None
        self._validation: kd.KitchenData | None = None
        self._open_loop: OpenLoop | None = None

    # --- data ---
    def load_data(self, show_progress: bool = False) -> kd.KitchenData:
        """The demonstrations, built and cached on first use (with a progress bar if asked)."""
        if self._data is None:
            self._data, _ = kd.scripted_with_bar(self.n_demos(), quiet=not show_progress, dart=self.dart)
        return self._data

    @staticmethod
    def n_demos() -> int:
        return int(os.environ.get("HARNESS_KITCHEN_DEMOS", kd.DEFAULT_DEMOS))

    def load_validation(self, show_progress: bool = False) -> kd.KitchenData:
        if self._validation is None:
            self._validation, _ = kd.scripted_with_bar(validation_demos(self.n_demos()), VALIDATION_SEED,
                                                       quiet=not show_progress,
                                                       desc="kitchen validation demonstrations")
        return self._validation

    def prepare(self) -> None:
        """Build the demonstrations (and the validation set) once, in the parent process, before any job
        runs."""
        self.load_data(show_progress=True)
        self.load_validation(show_progress=True)

    def _windows(self, data: kd.KitchenData) -> Dataset:
        obs = history_windows(data.states, data.lengths, self.history).astype(np.float32)
        return Dataset(data.name, obs, data.actions.astype(np.float32), data.fingerprint, OBS_MIN_STD)

    def demonstrations(self) -> Dataset:
        return self._windows(self.load_data())

    def validation(self) -> Dataset | None:
        return self._windows(self.load_validation())

    # --- evaluation ---
    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS, state_w: str | None = None) -> dict[str, float]:
        """100 rollouts (``n_eval``) scored against every demonstration; the state Wasserstein by the protocol
        ``state_w`` names (default: ``state_w_protocol()``)."""
        from envs.kitchen.rollout import rollout

        def act(obs: np.ndarray, step: int) -> np.ndarray:
            return policy.sample(obs, n=1, seed=seed * 1_000_003 + step)[:, 0]

        r = rollout(act, n_eval, history=self.history, steps=EPISODE_STEPS, workers=rollout_workers())
        artifact_dir.mkdir(parents=True, exist_ok=True)
        np.savez(artifact_dir / "rollouts.npz", states=r.states.astype(np.float32),
                 actions=r.actions.astype(np.float32), seeds=r.seeds)
        (artifact_dir / "rollouts.json").write_text(json.dumps({
            "tasks": list(TASKS), "episode_steps": EPISODE_STEPS, "seconds": r.seconds,
            "rollouts": [{"seed": int(seed), "completed": [[t, s] for t, s in c]}
                         for seed, c in zip(r.seeds, r.completions, strict=True)]}, indent=0))
        protocol = state_w or state_w_protocol()
        metrics = score(rollout_states(r.states), r.completions, reference(self.load_data()), protocol)
        metrics |= rollout_actions(r.actions, self.action_low, self.action_high)
        t0 = time.perf_counter()
        if (ref := self.open_loop()) is not None:
            metrics |= diagnose(policy, ref, seed) | {"eval/openloop_seconds": time.perf_counter() - t0}
        return metrics | {f"eval/{k}_seconds": v for k, v in r.seconds.items()}

    def open_loop(self) -> OpenLoop | None:
        """The open-loop diagnosis's windows of the validation demonstrations (None: the env has none)."""
        if self._open_loop is None:
            held_out = self.validation()
            if held_out is None or not len(held_out):
                return None
            self._open_loop = OpenLoop(self.demonstrations(), held_out, self.action_low, self.action_high)
        return self._open_loop

    def evaluate_curve(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                       options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        """A learning-curve point: the state Wasserstein by the subsample protocol (the curves do not draw it;
        the exact value costs minutes per evaluation)."""
        return self.evaluate(policy, n_eval, seed, artifact_dir, options, state_w="subsample")

    def rescore(self, artifact_dir: Path, dataset_fingerprint: str) -> dict[str, float]:
        """The exact state Wasserstein of a run's stored rollouts (``rollouts.npz``) against its
        demonstrations."""
        data = self.load_data()
        local = self.demonstrations().fingerprint
        # a run's fingerprint is its training subset's: the set's, then ":<size>" when a budget capped it
        if dataset_fingerprint and dataset_fingerprint.split(":")[0] != local.split(":")[0]:
            raise ValueError(f"the run was scored against dataset {dataset_fingerprint}, not the local "
                             f"{data.name} ({local}): rebuild that set to rescore it")
        with np.load(artifact_dir / "rollouts.npz") as z:
            states = z["states"]
        t0 = time.perf_counter()
        out = state_w_metrics(rollout_states(states), reference(data), "exact")
        return out | {"metrics/state_wasserstein_seconds": time.perf_counter() - t0}

    def eval_protocol(self, options: RunOptions = NO_OPTIONS) -> str:
        return f"state_w={state_w_protocol()}"

    def planned_scoring(self, n_eval: int) -> ScoringCost | None:
        """Under the exact protocol, a final evaluation's exact state Wasserstein (minutes: a column-
        generation solve, which a plan's few timed rollouts do not show) and the exact reference row still to
        compute, both priced by the row's draws cached beside the dataset: each is 100 demonstrations scored
        exactly against all, as a final evaluation's 100 rollouts are, and keeps its time. Per rollout, not
        per state: the solve's time follows how the states spread more than their number (docs/results.md)."""
        if state_w_protocol() != "exact":
            return None
        data = self.load_data()
        draws = scored_draws(data, "exact")
        times = [d["metrics/state_wasserstein_seconds"] for d in draws.values()
                 if isinstance(d.get("metrics/state_wasserstein_seconds"), float)]
        what = "the exact state Wasserstein"
        row = (f"the exact reference row of {data.name} ({data.fingerprint}): {SUBSAMPLE_DRAWS} draws of "
               f"{SUBSAMPLE_DEMOS} demonstrations, once per dataset")
        if not times:
            return ScoringCost(None, None, what, row, f"not measured: no draw of that row is cached beside "
                                                      f"{data.name} yet (`harness report` scores it; its "
                                                      "draws then price both)")
        each = float(np.median(times))
        n = min(SUBSAMPLE_DEMOS, len(data.lengths))
        final = each * n_eval / n
        how = (f"{n_eval} rollouts priced as {n} demonstrations: the median exact state Wasserstein time of "
               f"the {len(times)} of {SUBSAMPLE_DRAWS} reference draws cached beside {data.name}, "
               f"{each:,.0f} s a draw, timed where they were scored")
        return ScoringCost(final, (SUBSAMPLE_DRAWS - len(draws)) * each, what, row, how)

    def rescored_protocol(self) -> str:
        return "state_w=exact"

    def per_rollout(self, artifact: Any) -> dict[str, np.ndarray]:
        """Tasks completed per rollout, Tasks>=k and each first task as 0/1, from ``rollouts.json``."""
        path = artifact("rollouts.json")
        if path is None:
            return {}
        rollouts = json.loads(Path(path).read_text())["rollouts"]
        n = np.array([len(r["completed"]) for r in rollouts], dtype=np.float64)
        first = [r["completed"][0][0] if r["completed"] else "none" for r in rollouts]
        return {"tasks_mean": n, **{f"tasks_ge_{k}": (n >= k).astype(np.float64) for k in range(1, 6)},
                "first_task_step": first_steps([[tuple(c) for c in r["completed"]] for r in rollouts]),
                **{f"first/{t}": np.array([f == t for f in first], dtype=np.float64)
                   for t in (*TASKS, "none")}}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "episode_steps": EPISODE_STEPS, "tasks": list(TASKS)}


@ENVS.register("kitchen-dart-v0")
class KitchenDartEnv(KitchenEnv):
    """Franka kitchen trained on scripted demonstrations with DART noise (DART_NOISE on executed actions)."""

    dart = DART_NOISE

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "dart": self.dart}


@ENVS.register("kitchen-real-v0")
class KitchenRealEnv(KitchenEnv):
    """Franka kitchen trained on real demonstrations imported with `harness data kitchen --import PATH`."""

    dataset_name = "kitchen-imported"

    def load_data(self, show_progress: bool = False) -> kd.KitchenData:
        if self._data is None:
            self._data = kd.load(kd.data_dir() / self.dataset_name)
        return self._data

    def prepare(self) -> None:
        self.load_data()

    def validation(self) -> Dataset | None:
        """None: an imported set has no held-out part yet (every imported demonstration trains)."""
        return None

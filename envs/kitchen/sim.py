"""FrankaKitchen-v1 (gymnasium-robotics) with the paper's 30-d state, a task log, and many episodes at once.

Importing this module imports nothing heavy; making a :class:`KitchenSim` imports gymnasium,
gymnasium-robotics and MuJoCo.

State layout (30-d, the paper's): robot joint positions (9: 7 arm joints, 2 fingers), then
object joint positions (21), both as the env observes them (with its observation noise). The
env's 59-d ``observation`` is robot qpos (0:9), robot qvel (9:18), object qpos (18:39), object
qvel (39:59).

One gym env costs about 0.25 s and 65 MB to make (it compiles the model), so a simulator holds
``slots`` episodes on one env: each slot has its own ``MjData``, observation-noise generator and
task bookkeeping, swapped into the env around each ``reset``/``step``. The env's own ``step``
runs unchanged, so a slot behaves exactly like a separate env (a test checks it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs.kitchen.tasks import ACTION_DIM, EPISODE_STEPS, STATE_DIM, TASKS  # noqa: F401  (re-exported)

#: the 30-d state's columns in the env's 59-d observation
STATE_COLUMNS = np.r_[0:9, 18:39]


def state_of(observation: np.ndarray) -> np.ndarray:
    """The paper's 30-d state (robot qpos + object qpos) from the env's 59-d observation."""
    return np.asarray(observation, dtype=np.float64)[..., STATE_COLUMNS]


@dataclass
class _Slot:
    data: Any
    last_qpos: np.ndarray | None = None
    rng: Any = None
    tasks_left: set[str] = field(default_factory=set)
    done: list[str] = field(default_factory=list)
    completions: list[tuple[str, int]] = field(default_factory=list)
    t: int = 0


class KitchenSim:
    """A FrankaKitchen-v1 with all 7 tasks and ``slots`` independent episodes; logs (task, step)
    completions."""

    def __init__(self, slots: int = 1) -> None:
        import contextlib
        import io

        import gymnasium as gym
        import mujoco

        with contextlib.redirect_stderr(io.StringIO()):  # its import prints a notice about the Adroit envs
            import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        # the unwrapped env: no time limit or checker wrappers (the episode length is ours)
        self.env = gym.make("FrankaKitchen-v1", tasks_to_complete=list(TASKS),
                            terminate_on_tasks_completed=False, disable_env_checker=True).unwrapped
        self.model = self.env.model
        self._slots = [_Slot(self.env.data)] + [_Slot(mujoco.MjData(self.model)) for _ in range(slots - 1)]
        self._active = 0

    @property
    def slots(self) -> int:
        return len(self._slots)

    def _enter(self, i: int) -> _Slot:
        if i != self._active:
            self._leave()
            s = self._slots[i]
            self.env.data = self.env.robot_env.data = s.data
            self.env.robot_env._last_robot_qpos = s.last_qpos
            if s.rng is not None:
                self.env.robot_env._np_random = s.rng
            self.env.tasks_to_complete = s.tasks_left
            self.env.episode_task_completions = s.done
            self._active = i
        return self._slots[i]

    def _leave(self) -> None:
        s = self._slots[self._active]
        s.last_qpos = getattr(self.env.robot_env, "_last_robot_qpos", None)
        s.rng = self.env.robot_env._np_random
        s.tasks_left = self.env.tasks_to_complete
        s.done = self.env.episode_task_completions

    def reset(self, seed: int, slot: int = 0) -> np.ndarray:
        s = self._enter(slot)
        obs, _ = self.env.reset(seed=int(seed))
        s.completions, s.t = [], 0
        return state_of(obs["observation"])

    def step(self, action: np.ndarray, slot: int = 0) -> np.ndarray:
        s = self._enter(slot)
        obs, _, _, _, info = self.env.step(np.asarray(action, dtype=np.float64))
        s.t += 1
        for task in info["step_task_completions"]:
            s.completions.append((task, s.t))
        return state_of(obs["observation"])

    # --- the active slot's view (the demonstrator drives slot 0) ---
    @property
    def data(self) -> Any:
        return self._slots[self._active].data

    @property
    def t(self) -> int:
        return self._slots[self._active].t

    @property
    def completions(self) -> list[tuple[str, int]]:
        return self._slots[self._active].completions

    @property
    def completed(self) -> list[str]:
        return [task for task, _ in self.completions]

    @property
    def observed_qpos(self) -> np.ndarray:
        """The (noisy) robot joint positions the env converts the next action against."""
        return self.env.robot_env._last_robot_qpos

    def slot_completions(self, slot: int) -> list[tuple[str, int]]:
        return list(self._slots[slot].completions)

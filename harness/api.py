"""The contracts between the core and its plug-ins: datasets, environments, policies."""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Dataset:
    """Demonstrations as (observation, action) pairs, with a content fingerprint."""

    name: str
    obs: np.ndarray
    actions: np.ndarray
    fingerprint: str

    def __post_init__(self) -> None:
        if len(self.obs) != len(self.actions):
            raise ValueError(f"dataset {self.name}: {len(self.obs)} observations but {len(self.actions)} actions")

    def __len__(self) -> int:
        return len(self.actions)

    def subset(self, n: int, seed: int = 0) -> Dataset:
        """A fixed-seed subset of ``n`` examples (the whole set when n is 0 or too large)."""
        if n <= 0 or n >= len(self):
            return self
        idx = np.sort(np.random.default_rng(seed).choice(len(self), n, replace=False))
        return Dataset(f"{self.name}[{n}]", self.obs[idx], self.actions[idx], f"{self.fingerprint}:{n}")


def fingerprint(*arrays: np.ndarray, salt: str = "") -> str:
    """A short content hash of arrays (shape, dtype and bytes)."""
    h = hashlib.sha256(salt.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:12]


class Policy(Protocol):
    """What an environment's evaluation needs from a trained method."""

    def sample(self, obs: np.ndarray, n: int = 1, seed: int | None = None) -> np.ndarray:
        """Actions of shape (batch, n, action_dim) for observations of shape (batch, *obs_shape)."""
        ...


class Env(ABC):
    """An environment: its demonstrations and how a policy is scored on it."""

    registry_name: str = ""
    obs_shape: tuple[int, ...]
    action_dim: int
    #: the box actions live in (demonstrations and the scoring use it; models see normalised actions)
    action_low: np.ndarray
    action_high: np.ndarray

    @abstractmethod
    def demonstrations(self) -> Dataset:
        """The env's default demonstration dataset (deterministic)."""

    @abstractmethod
    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path) -> dict[str, float]:
        """Score ``policy``; write what reports need (samples, rollouts) under ``artifact_dir``."""

    def describe(self) -> dict[str, Any]:
        return {"obs_shape": list(self.obs_shape), "action_dim": self.action_dim}

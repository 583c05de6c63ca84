"""The contracts between the core and its plug-ins: datasets, environments, policies, methods, data builders.

Everything a plug-in may be asked for is declared here, with what it means when it is left
out; the core calls these names and nothing else (no ``getattr`` probing).
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from harness.specs import NO_OPTIONS, RunOptions


class FrameWindows:
    """Observations that are each the last ``history`` frames of an episode, with every frame stored once.

    Row ``i`` is ``frames[starts[i] : starts[i] + history]``: an episode's frames are stored after
    ``history - 1`` copies of its first (as a reset shows them), so a window never crosses episodes.
    Pixel datasets use it: 45,000 windows of 4 frames of 96 x 54 RGB are 2.8 GB stacked, 0.7 GB as frames.
    Indexing with an int, a slice or an index array gives the stacked NumPy rows; ``take`` a subset
    that stays windowed.
    """

    def __init__(self, frames: np.ndarray, starts: np.ndarray, history: int) -> None:
        self.frames = frames
        self.starts = np.asarray(starts, dtype=np.int64)
        self.history = history
        if len(self.starts) and (self.starts.min() < 0 or self.starts.max() + history > len(frames)):
            raise ValueError(f"frame windows run past the {len(frames)} stored frames")

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.starts), self.history, *self.frames.shape[1:])

    @property
    def dtype(self) -> np.dtype:
        return self.frames.dtype

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, idx: Any) -> np.ndarray:
        starts = self.starts[idx]
        return self.frames[np.asarray(starts)[..., None] + np.arange(self.history)]

    def take(self, idx: np.ndarray) -> FrameWindows:
        return FrameWindows(self.frames, self.starts[idx], self.history)

    def __array__(self, *args: Any, **kwargs: Any) -> np.ndarray:
        raise TypeError(f"frame windows are not stacked whole ({self.shape} would be "
                        f"{np.prod(self.shape) * self.frames.itemsize / 1e9:.1f} GB): index them, or take() "
                        "a subset")

    def __iter__(self) -> Any:
        raise TypeError("frame windows are not iterated row by row: index them with an array of rows")


@dataclass(frozen=True)
class Dataset:
    """Demonstrations as (observation, action) pairs, with a content fingerprint."""

    name: str
    #: (N, *obs_shape), or the same as frame windows (pixel histories stored once per frame)
    obs: np.ndarray | FrameWindows
    actions: np.ndarray
    fingerprint: str
    #: vector-observation features whose deviation is below this (in the observation's own units) are
    #: centred but not scaled when a method standardises them: they only carry sensor noise here, and
    #: scaling them would turn a small bump in a rollout into an input far outside training
    obs_min_std: float = 1e-3

    def __post_init__(self) -> None:
        if len(self.obs) != len(self.actions):
            raise ValueError(f"dataset {self.name}: {len(self.obs)} observations but "
                             f"{len(self.actions)} actions")

    def __len__(self) -> int:
        return len(self.actions)

    def subset(self, n: int, seed: int = 0) -> Dataset:
        """A fixed-seed subset of ``n`` examples (the whole set when n is 0 or too large)."""
        if n <= 0 or n >= len(self):
            return self
        idx = np.sort(np.random.default_rng(seed).choice(len(self), n, replace=False))
        obs = self.obs.take(idx) if isinstance(self.obs, FrameWindows) else self.obs[idx]
        return Dataset(f"{self.name}[{n}]", obs, self.actions[idx], f"{self.fingerprint}:{n}",
                       self.obs_min_std)


def fingerprint(*arrays: np.ndarray, salt: str = "") -> str:
    """A short content hash of arrays (shape, dtype and bytes)."""
    h = hashlib.sha256(salt.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:12]


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes (datasets check their stored arrays against their manifests with it)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: E(o, a): energies of shape (batch, n) for observations (batch, *obs_shape) and actions
#: (batch, n, action_dim)
EnergyFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class Policy(ABC):
    """What an environment's evaluation gets: a trained method with one job's sampler options fixed
    (``harness.job.BoundPolicy``). ``options`` and ``energy`` are optional: their defaults say
    "no sampler options" and "not an energy model"."""

    @abstractmethod
    def sample(self, obs: np.ndarray, n: int = 1, seed: int | None = None) -> np.ndarray:
        """Actions of shape (batch, n, action_dim) for observations of shape (batch, *obs_shape)."""

    @property
    def options(self) -> Mapping[str, Any]:
        """The job's resolved sampler options, defaults included; an env whose scores depend on them
        (the guidance weight ``w``) reads them here."""
        return {}

    @property
    def energy(self) -> EnergyFn | None:
        """The method's energy E(o, a) when it is an energy model (landscape figures), else None."""
        return None


@runtime_checkable
class EnergyModel(Protocol):
    """Optional part of a method: an energy function over actions (implicit BC)."""

    def energy(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Energies (batch, n) of actions (batch, n, action_dim) under observations (batch, *obs_shape)."""
        ...


#: what the core reads of a registered method class (checked when it registers); ``methods.base.Method``
#: provides them all
METHOD_ATTRIBUTES = ("Config", "Sampler", "archs", "encoders", "pretrained_encoders", "trains_as",
                     "relative_cost", "fit", "sample", "sampler_options", "save", "as_variant")


class MethodClass(Protocol):
    """A registered method class, as the core uses it.

    ``Config`` and ``Sampler`` are frozen dataclasses whose fields carry help texts; ``archs`` and
    ``encoders`` name what it can build (a suite naming another fails at expansion), and
    ``pretrained_encoders`` those of its encoders that load a local weights file; ``trains_as``
    names the method whose trained model a sampling variant reuses ("" for its own);
    ``relative_cost`` is a training step's rough cost against a plain network's (the executor starts
    costly tasks first). An instance fits, samples, saves, and becomes a sampling variant of itself.
    It may also be an :class:`EnergyModel`.
    """

    Config: ClassVar[type]
    Sampler: ClassVar[type]
    archs: ClassVar[tuple[str, ...]]
    encoders: ClassVar[tuple[str, ...]]
    pretrained_encoders: ClassVar[tuple[str, ...]]
    trains_as: ClassVar[str]
    relative_cost: ClassVar[float]


@dataclass(frozen=True)
class DataResult:
    """What a data builder hands back: a JSON-able summary and the same as lines for a person."""

    summary: dict[str, Any]
    text: str


ACTION_KINDS = ("continuous", "binary")


class DataBuilder(ABC):
    """Builds, verifies or imports an env's demonstration dataset: ``harness data <name>``.

    ``Config`` is a frozen dataclass of ``harness.config.option`` fields: its fields are the
    command's flags and their help texts its ``--help`` (as a method's config is for ``harness
    run``); its ``__post_init__`` rejects bad values with a ``ValueError`` naming the flag.
    """

    #: the name on the command line (``harness data kitchen``)
    name: ClassVar[str]
    Config: ClassVar[type]

    @abstractmethod
    def build(self, config: Any, quiet: bool = False) -> DataResult:
        """Build (or verify, or import) the dataset ``config`` describes; ``quiet``: no progress bars."""


@dataclass(frozen=True)
class Rescorable:
    """What ``harness rescore`` can compute again for an env's runs (``Env.rescore``): from which stored
    artifact, which metric a run carries (as 1.0) once its metrics are by the exact protocol, and the suffix
    of the values a run scored exactly at birth also keeps by the earlier protocol (``<metric><suffix>``),
    which a table shows until every run of it is exact (``harness.rescore.one_protocol``)."""

    artifact: str
    exact_flag: str
    earlier_suffix: str


@dataclass(frozen=True)
class ScoringCost:
    """What an env's scoring costs beyond what a plan's short timed evaluations show
    (``Env.planned_scoring``): a metric whose cost grows faster than the rollouts (the kitchen's exact state
    Wasserstein, minutes an evaluation), per final evaluation, and what it costs once per dataset (a
    reference row still to compute). ``None``: not measured."""

    final_s: float | None
    once_s: float | None
    #: what a final evaluation computes at that cost
    what: str
    #: what the once-per-dataset cost is (one per dataset: a plan counts it once)
    once: str
    #: where the figures come from
    how: str


class Env(ABC):
    """An environment: its demonstrations and how a policy is scored on it."""

    registry_name: str = ""
    obs_shape: tuple[int, ...]
    action_dim: int
    #: the box actions live in (demonstrations and the scoring use it; models see normalised actions)
    action_low: np.ndarray
    action_high: np.ndarray
    #: the builder behind ``harness data`` for this env's datasets (None: its data is made in memory)
    data_builder: ClassVar[type[DataBuilder] | None] = None
    #: what each action dimension is: ``continuous``, or ``binary`` (0 or 1, as a click: a method may model
    #: it as a class, as mse does by cross-entropy); empty: all continuous
    action_kinds: ClassVar[tuple[str, ...]] = ()
    #: what ``harness rescore`` can compute again from the runs' stored artifacts (None: nothing)
    rescorable: ClassVar[Rescorable | None] = None

    @abstractmethod
    def demonstrations(self) -> Dataset:
        """The env's default demonstration dataset (deterministic)."""

    @abstractmethod
    def evaluate(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                 options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        """Score ``policy``; write what reports need (samples, rollouts) under ``artifact_dir``; ``options``:
        what ``harness run`` passes on (``--realtime``)."""

    def evaluate_curve(self, policy: Policy, n_eval: int, seed: int, artifact_dir: Path,
                       options: RunOptions = NO_OPTIONS) -> dict[str, float]:
        """Score ``policy`` at a learning-curve point (a model still training). Default: as ``evaluate``; an
        env may leave out there what is costly and not drawn as a curve."""
        return self.evaluate(policy, n_eval, seed, artifact_dir, options)

    def rescore(self, artifact_dir: Path, dataset_fingerprint: str) -> dict[str, float]:
        """Metrics computed again from what an earlier ``evaluate`` stored under ``artifact_dir`` (``harness
        rescore``: a metric made exact after the runs). Default: this env has nothing to rescore."""
        raise NotImplementedError(f"{type(self).__name__} has no metric to rescore")

    def validation(self) -> Dataset | None:
        """Held-out demonstrations for the validation loss every training run logs (None: none).

        Demonstrations the model never trains on, from the same source as ``demonstrations()``."""
        return None

    def prepare(self) -> None:
        """Build what every job of this env shares (a cached dataset), once, in the ``harness run``
        process before any worker starts, with progress shown. Default: nothing to build."""

    def eval_protocol(self, options: RunOptions = NO_OPTIONS) -> str:
        """What an evaluation's numbers depend on beyond the env, its data and the seed (a metric's protocol,
        a timing rule; under ``options``), recorded with every run; runs that differ in it are not put side by
        side. Default: ""."""
        return ""

    def per_rollout(self, artifact: Callable[[str], Path | None]) -> dict[str, np.ndarray]:
        """Metrics of a run per rollout (for confidence intervals over rollouts), read from its artifacts:
        ``artifact(name)`` gives a local copy of one (None when the run has none). Default: none."""
        return {}

    def planned_scoring(self, n_eval: int) -> ScoringCost | None:
        """What a final evaluation of ``n_eval`` rollouts costs beyond what ``harness plan`` times (a few
        rollouts of a model, whose costs it scales linearly). Default: None, nothing beyond them."""
        return None

    def rescored_protocol(self) -> str:
        """The ``eval_protocol`` of a run after ``rescore`` (default: unchanged)."""
        return self.eval_protocol()

    def describe(self) -> dict[str, Any]:
        """The env's fixed settings, as ``harness run --dry-run --json`` shows them."""
        return {"obs_shape": list(self.obs_shape), "action_dim": self.action_dim,
                **({"action_kinds": list(self.action_kinds)} if self.action_kinds else {}),
                "action_low": np.asarray(self.action_low).tolist(),
                "action_high": np.asarray(self.action_high).tolist()}

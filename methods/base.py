"""What every method shares: normalisation, the training loop, seeding, save/load.

A method subclasses ``Method``, declares its frozen ``Config`` dataclass, builds its
network in ``build`` and defines ``loss`` and ``sample_normalised``. Action and observation
(de)normalisation and checkpoints are here, the training loop (Adam, the budget's schedule, the NaN
check, resume) in ``methods.training``, identical for all.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from harness.api import Dataset, FrameWindows
from harness.config import replace_checked, to_dict
from harness.device import resolve_device
from harness.resume import ResumeFile
from harness.specs import Budget
from methods.nets import ARCHS, ENCODERS, PRETRAINED_ENCODERS, net_config, split_history
from methods.training import (  # noqa: F401  (the names methods and tests import from here)
    VALIDATION_POINTS,
    VALIDATION_SEED,
    NonFiniteLoss,
    Progress,
    autocast,
    compiled_head,
    compiles,
    train,
    validation_points,
)


@dataclass(frozen=True)
class NoSamplerOptions:
    """This method has no sampling options."""


class Method(ABC):
    """A behaviour-cloning method: fit p(a|o) on demonstrations, then sample actions."""

    Config: ClassVar[type]
    Sampler: ClassVar[type] = NoSamplerOptions
    registry_name: ClassVar[str] = ""
    #: a sampling variant names the method whose trained model it reuses (diffusion_x -> diffusion_bc)
    trains_as: ClassVar[str] = ""
    #: rough cost of a training step relative to a plain network's (schedules long tasks first)
    relative_cost: ClassVar[float] = 1.0
    #: the architectures and observation encoders it can build (methods.nets)
    archs: ClassVar[tuple[str, ...]] = ARCHS
    encoders: ClassVar[tuple[str, ...]] = ENCODERS
    pretrained_encoders: ClassVar[tuple[str, ...]] = PRETRAINED_ENCODERS
    #: a long training of a transformer may run its head compiled (methods.training.compiles); not a method
    #: whose loss differentiates through the network twice (torch.compile has no double backward)
    compiled_training: ClassVar[bool] = True

    def __init__(self, config: Any, obs_shape: tuple[int, ...], action_dim: int, arch: str, seed: int = 0,
                 encoder: str = "auto", encoder_weights: str = "", device: str = "cpu",
                 action_kinds: tuple[str, ...] = (), action_box: tuple[Any, Any] | None = None) -> None:
        self.config = config
        #: the env's action box (low, high), for ``action_scaling="box01"``; None: not known
        self.action_box = action_box
        #: each action dimension's kind (``harness.api.Env.action_kinds``): continuous or binary
        self.action_kinds = tuple(action_kinds) or ("continuous",) * action_dim
        if len(self.action_kinds) != action_dim:
            raise ValueError(f"{len(self.action_kinds)} action kinds for {action_dim} action dimensions")
        #: where the network, its training and its sampling run (``resolve_device``); arrays in and out are
        #: NumPy
        self.device = torch.device(resolve_device(device))
        self.obs_shape = tuple(obs_shape)
        self.action_dim = action_dim
        self.arch = arch
        self.seed = seed
        #: what ``methods.nets.Network`` needs beside the shapes: the observation encoder and the network
        #: choices of the config (``methods.nets.NetConfig``)
        self.encoder_options = {"encoder": encoder, "encoder_weights": encoder_weights,
                                "net": net_config(config)}
        torch.manual_seed(seed)
        with self.on_device():  # parameters and schedule constants are made on the device
            self.net = self.build()
            self.act_mean = torch.zeros(action_dim)
            self.act_std = torch.ones(action_dim)
        #: per-feature statistics of vector observations (None: images, or not fitted: no scaling)
        self.obs_mean: torch.Tensor | None = None
        self.obs_std: torch.Tensor | None = None
        self.extra_state: dict[str, Any] = {}

    # --- what a method defines -------------------------------------------------------------
    @abstractmethod
    def build(self) -> nn.Module:
        """The network (from ``methods.nets``), built from the config and shapes."""

    @abstractmethod
    def loss(self, obs: torch.Tensor, actions: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """The training loss of a batch of observations and normalised actions."""

    @abstractmethod
    def sample_normalised(self, obs: torch.Tensor, n: int, gen: torch.Generator,
                          sampler: Any) -> torch.Tensor:
        """``n`` normalised actions per observation: shape (batch, n, action_dim)."""

    def prepare(self, actions: np.ndarray) -> None:
        """Hook before training, given all normalised training actions (e.g. fit K-Means)."""

    # --- shared behaviour --------------------------------------------------------------------
    def fit(self, dataset: Dataset, budget: Budget, progress: Progress | None = None,
            at_fraction: Callable[[float, int], None] | None = None, validation: Dataset | None = None,
            on_validation: Callable[[int, float], None] | None = None,
            resume: ResumeFile | None = None) -> dict[str, float]:
        """Train under ``budget``; returns training summaries (final loss, seconds, steps, and the final
        validation loss when ``validation`` demonstrations are given).

        ``at_fraction(fraction, samples_seen)`` is called with the network in eval mode after each of
        the budget's ``eval_fractions`` of the steps (learning curves); ``on_validation(samples_seen,
        loss)`` with the validation loss ``validation_points`` times. Neither counts as training time.
        With ``resume``, training starts from its file where one is there (a run killed part way) and
        writes it after a step every ``resume.every_s`` seconds: the resumed run ends with the same
        weights, to the bit, as one never stopped.
        """
        with self.on_device():
            return train(self, dataset, budget, progress, at_fraction, validation, on_validation, resume)

    def steps_as_in(self, total_steps: int) -> contextlib.AbstractContextManager[None]:
        """Inside, ``fit``'s steps run as a run of ``total_steps`` steps runs them (a long transformer run's
        head compiled: methods.training.compiles), so that a few timed steps (``harness plan``) cost what the
        run's do."""
        return compiled_head(self.net, compiles(self, total_steps))

    def fit_statistics(self, dataset: Dataset, saved: dict[str, Any] | None) -> tuple[Any, torch.Tensor]:
        """The training set's normalisation fitted (or, from a resume file, restored as it was, with the
        prepared state: cluster centres) and the set normalised by it, on the model's device."""
        if saved is None:
            self.act_mean, self.act_std = self.action_scaling(np.asarray(dataset.actions, dtype=np.float32))
            self.fit_obs_scaling(dataset.obs, dataset.obs_min_std)
        else:
            self.act_mean, self.act_std = saved["act_mean"], saved["act_std"]
            self.obs_mean, self.obs_std = saved["obs_mean"], saved["obs_std"]
            self.extra_state = saved["extra_state"]
        self._to_device()
        obs_t, act_t = self.normalised(dataset)
        if saved is None:
            self.prepare(act_t.cpu().numpy())
            self._to_device()
        return obs_t, act_t

    def action_scaling(self, acts: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(offset, scale) of the training actions by the config's ``action_scaling``: the model sees
        (a - offset) / scale."""
        kind = net_config(self.config).action_scaling
        if kind == "zscore":
            offset, scale = acts.mean(0), acts.std(0) + 1e-6
        elif kind == "none":
            offset, scale = np.zeros(acts.shape[1]), np.ones(acts.shape[1])
        elif kind == "box01":
            if self.action_box is None:
                raise ValueError("action_scaling box01 needs the env's action box (action_box), which this "
                                 "model was not given; use zscore, none or minmax")
            low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), acts.shape[1:])
                         for b in self.action_box)
            offset, scale = low, high - low
        else:  # minmax
            lo, hi = acts.min(0).astype(np.float64), acts.max(0).astype(np.float64)
            offset, scale = (hi + lo) / 2, (hi - lo) / 2 + 1e-6
        return (torch.from_numpy(np.array(offset, dtype=np.float32)),
                torch.from_numpy(np.array(scale, dtype=np.float32)))

    def normalised(self, data: Dataset) -> tuple[torch.Tensor | _Windows, torch.Tensor]:
        """Observations and actions of ``data`` scaled with the training set's statistics (frame windows
        stay windows: a batch's rows are gathered when indexed)."""
        if isinstance(data.obs, FrameWindows):
            obs: torch.Tensor | _Windows = _Windows(data.obs, self.device)
        else:
            obs = self.scale_obs(torch.from_numpy(np.ascontiguousarray(data.obs)).to(self.device))
        acts = (torch.from_numpy(np.asarray(data.actions, dtype=np.float32)).to(self.device) - self.act_mean)
        return obs, acts / self.act_std

    def on_device(self) -> contextlib.AbstractContextManager:
        """Tensors made inside default to the model's device. On the CPU nothing is entered: torch's
        device context is a function mode that costs every operator a Python call."""
        return self.device if self.device.type != "cpu" else contextlib.nullcontext()

    def _to_device(self) -> None:
        """Move the fitted statistics and extra state (cluster centres, bounds) to the model's device."""
        for key, value in self.extra_state.items():
            if isinstance(value, torch.Tensor):
                self.extra_state[key] = value.to(self.device)
        if self.obs_mean is not None and self.obs_std is not None:
            self.obs_mean, self.obs_std = self.obs_mean.to(self.device), self.obs_std.to(self.device)
        self.act_mean, self.act_std = self.act_mean.to(self.device), self.act_std.to(self.device)

    def validation_loss(self, obs: torch.Tensor, actions: torch.Tensor, batch: int, precision: str) -> float:
        """The training loss on held-out (normalised) demonstrations, in eval mode, with fixed noise: the
        same value for the same weights, comparable along a run and across methods of one loss. Gradients
        stay on: a loss may differentiate inside (the Langevin energy model's chain and penalty); none
        reaches the weights (no backward, no optimiser step)."""
        was_training = self.net.training
        self.net.eval()
        gen = torch.Generator(device=self.device).manual_seed(VALIDATION_SEED)
        total = 0.0
        try:
            for i in range(0, len(actions), batch):
                with autocast(precision, self.device.type):
                    loss = self.loss(obs[i:i + batch], actions[i:i + batch], gen)
                total += float(loss.detach()) * len(actions[i:i + batch])
        finally:
            self.net.train(was_training)
        return total / len(actions)

    def as_variant(self, cls: type[Method]) -> Method:
        """This trained model as a sampling variant ``cls`` (which must train as this method)."""
        family = (self.trains_as or self.registry_name) == (cls.trains_as or cls.registry_name)
        if not (family or isinstance(self, cls) or issubclass(cls, type(self))):
            raise TypeError(f"{cls.registry_name} cannot reuse a trained {self.registry_name}")
        variant = cls.__new__(cls)
        variant.__dict__.update(self.__dict__)
        return variant

    def fit_obs_scaling(self, obs: np.ndarray | FrameWindows, min_std: float = 1e-3) -> None:
        """Standardise vector observations per feature (over every step of a history); images keep
        their pixel scaling. Near-constant features (deviation below ``min_std``, the dataset's
        ``obs_min_std``: a joint that only carries sensor noise) are centred but not scaled, so a
        rollout that bumps them sees a small input, not one far outside anything it trained on."""
        _, step_shape = split_history(self.obs_shape)
        if len(step_shape) != 1:
            return
        flat = np.asarray(obs).reshape(-1, step_shape[0]).astype(np.float64)
        std = flat.std(0)
        self.obs_mean = torch.from_numpy(flat.mean(0).astype(np.float32))
        self.obs_std = torch.from_numpy(np.where(std < min_std, 1.0, std).astype(np.float32))

    def scale_obs(self, obs: torch.Tensor) -> torch.Tensor:
        if self.obs_mean is None:
            return obs
        return (obs - self.obs_mean) / self.obs_std

    def sampler_options(self, options: dict[str, Any] | None) -> Any:
        return replace_checked(self.Sampler(), dict(options or {}),
                               f"sampler options of {self.registry_name}")

    @torch.no_grad()
    def sample(self, obs: np.ndarray, n: int = 1, seed: int | None = None,
               sampler: dict[str, Any] | None = None) -> np.ndarray:
        """``n`` actions per observation, shape (batch, n, action_dim), in the env's action units."""
        self.net.eval()
        options = self.sampler_options(sampler)
        with self.on_device():
            gen = torch.Generator(device=self.device).manual_seed(self.seed if seed is None else seed)
            obs_t = self.scale_obs(torch.as_tensor(np.ascontiguousarray(obs)).to(self.device))
            out = self.sample_normalised(obs_t, n, gen, options)
            return (out * self.act_std + self.act_mean).cpu().numpy()

    def save(self, path: Path) -> None:
        torch.save({
            "method": self.registry_name, "config": to_dict(self.config), "obs_shape": self.obs_shape,
            "action_dim": self.action_dim, "arch": self.arch, "seed": self.seed,
            "encoder": self.encoder_options["encoder"], "action_kinds": list(self.action_kinds),
            "state_dict": self.net.state_dict(), "act_mean": self.act_mean, "act_std": self.act_std,
            "obs_mean": self.obs_mean, "obs_std": self.obs_std, "extra_state": self.extra_state,
        }, path)

    @classmethod
    def load(cls, path: Path, device: str = "cpu") -> Method:
        # tensors and plain values only: a checkpoint read from any tracking store runs no pickled code
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        if cls.registry_name and ckpt["method"] != cls.registry_name:
            raise ValueError(f"{path}: a {ckpt['method']} checkpoint, not {cls.registry_name}")
        cfg = replace_checked(cls.Config(), {k: _untuple(v) for k, v in ckpt["config"].items()}, str(path))
        # the weights file was only the starting point: the checkpoint holds the trained encoder
        m = cls(cfg, tuple(ckpt["obs_shape"]), ckpt["action_dim"], ckpt["arch"], ckpt["seed"],
                encoder=ckpt.get("encoder", "auto"), device=device,
                action_kinds=tuple(ckpt.get("action_kinds", ())))
        m.net.load_state_dict(ckpt["state_dict"])
        m.act_mean, m.act_std = ckpt["act_mean"], ckpt["act_std"]
        m.obs_mean, m.obs_std = ckpt.get("obs_mean"), ckpt.get("obs_std")
        m.extra_state = ckpt["extra_state"]
        m._to_device()
        m.net.eval()
        return m


class _Windows:
    """``FrameWindows`` as tensors on the model's device: the frames once, a batch's rows gathered when
    indexed."""

    def __init__(self, windows: FrameWindows, device: torch.device) -> None:
        self.frames = torch.from_numpy(windows.frames).to(device)
        self.starts = torch.from_numpy(windows.starts).to(device)
        self.offsets = torch.arange(windows.history, device=device)

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, idx: torch.Tensor | slice) -> torch.Tensor:
        return self.frames[self.starts[idx].unsqueeze(-1) + self.offsets]


def _untuple(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def load_checkpoint(path: Path, device: str = "cpu") -> Method:
    """Load any registered method's checkpoint."""
    from harness.registry import METHODS

    name = torch.load(path, map_location="cpu", weights_only=True)["method"]
    return METHODS.get(name).load(path, device)

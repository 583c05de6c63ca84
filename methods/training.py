"""The training loop every method shares, as a short loop over named steps.

``train`` reads top to bottom: plan the steps, fit (or restore) the normalisation, build the optimiser, then
per step draw a batch, take an optimiser step, and at their points compute the validation loss, evaluate a
learning-curve point and write the resume file. The clock counts training time only: the validation, the
curve points and the resume files are paused out of it.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from harness.api import Dataset
from harness.config import stable_hash, to_dict
from harness.resume import ResumeFile
from harness.specs import Budget, planned_steps, steps_per_epoch
from methods.nets import net_config

if TYPE_CHECKING:
    from methods.base import Method

#: progress(step, total_steps, loss) is called during training
Progress = Callable[[int, int, float], None]
#: the validation loss is computed at most this many times over a training run (and at its end)
VALIDATION_POINTS = 32
#: all the validation passes of a run together see at most this share of the examples its training sees (a
#: pass is forward only): fewer points where the held-out set is large beside a short run
VALIDATION_SHARE = 0.25
#: the validation loss draws its noise (diffusion's tau and epsilon) from this fixed seed, every time
VALIDATION_SEED = 12345
#: a transformer on the CPU trains with its head compiled (Network.compile_head) in runs of at least this many
#: steps: a compile costs about 20 s (a few from Inductor's on-disk cache), which shorter runs would not win
#: back; ``HARNESS_COMPILE=0`` keeps every run eager
COMPILE_MIN_STEPS = 2000


def compiles(method: Method, total_steps: int) -> bool:
    """Whether a run of ``total_steps`` trains ``method`` with its network's head compiled."""
    return (method.arch == "transformer" and method.compiled_training and method.device.type == "cpu"
            and total_steps >= COMPILE_MIN_STEPS and os.environ.get("HARNESS_COMPILE", "1") != "0")


class NonFiniteLoss(FloatingPointError):
    """Training produced a NaN or infinite loss."""


def validation_points(total_steps: int, batch: int, n_validation: int) -> int:
    """How many times a run of ``total_steps`` steps at ``batch`` computes the validation loss over
    ``n_validation`` held-out examples: ``VALIDATION_SHARE`` of its training examples' worth, between 1 (at
    the end only) and ``VALIDATION_POINTS``."""
    if n_validation <= 0:
        return 0
    return int(min(VALIDATION_POINTS, max(1, VALIDATION_SHARE * total_steps * batch // n_validation)))


@dataclass(frozen=True)
class Plan:
    """How many examples, of what batch, for how many steps."""

    n: int
    batch: int
    steps_per_epoch: int
    total: int

    @staticmethod
    def of(n: int, budget: Budget) -> Plan:
        batch = min(budget.batch_size, n)
        return Plan(n, batch, steps_per_epoch(n, budget), planned_steps(n, budget))


class Optimiser:
    """Adam (fused: one kernel for all parameters), the budget's learning-rate schedule and, with
    ``ema_decay``, the exponential moving average of the weights that sampling and the checkpoint use."""

    def __init__(self, net: torch.nn.Module, budget: Budget, total: int, ema_decay: float) -> None:
        self.opt = torch.optim.Adam(net.parameters(), lr=budget.lr, fused=True)
        self.sched = (torch.optim.lr_scheduler.CosineAnnealingLR(self.opt, T_max=max(total, 1))
                      if budget.lr_schedule == "cosine" else None)
        self.ema = (AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(ema_decay), use_buffers=True)
                    if ema_decay else None)

    def step(self, net: torch.nn.Module, loss: torch.Tensor) -> None:
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        if self.sched is not None:
            self.sched.step()
        if self.ema is not None:
            self.ema.update_parameters(net)

    def state(self) -> dict[str, Any]:
        return {"opt": self.opt.state_dict(),
                "sched": self.sched.state_dict() if self.sched is not None else {},
                "ema": self.ema.state_dict() if self.ema is not None else {}}

    def restore(self, saved: dict[str, Any]) -> None:
        self.opt.load_state_dict(saved["opt"])
        if self.sched is not None:
            self.sched.load_state_dict(saved["sched"])
        if self.ema is not None:
            self.ema.load_state_dict(saved["ema"])


@dataclass
class Loop:
    """Where the loop is: its step, the epoch's order and place in it, the losses so far."""

    step: int = 0
    last: float = float("nan")
    smooth: float | None = None
    val_loss: float = float("nan")
    perm: torch.Tensor | None = None
    pos: int = 0

    def next_batch(self, plan: Plan, gen: torch.Generator) -> torch.Tensor | None:
        """The next batch's indices (a new epoch's order when one ends); None for a last batch of one
        example, which BatchNorm cannot train on."""
        if self.perm is None or self.pos >= plan.n:
            self.perm, self.pos = torch.randperm(plan.n, generator=gen), 0
        idx = self.perm[self.pos : self.pos + plan.batch]
        self.pos += plan.batch
        return None if len(idx) < 2 < plan.n else idx

    def record(self, loss: float) -> None:
        self.step += 1
        self.last = loss
        self.smooth = loss if self.smooth is None else 0.98 * self.smooth + 0.02 * loss


class Clock:
    """Training seconds: wall time less the pauses, counted on from ``trained_s`` (a resumed run); the steady
    rate leaves out the steps before ``warm_step`` (allocator, kernel selection)."""

    def __init__(self, trained_s: float, warm_step: int) -> None:
        self.t0 = time.perf_counter() - trained_s
        self.paused_s = 0.0
        self.warm_step = warm_step
        self.t_warm: float | None = None
        self.paused_at_warm = 0.0

    @contextlib.contextmanager
    def pause(self) -> Iterator[None]:
        t = time.perf_counter()
        try:
            yield
        finally:
            self.paused_s += time.perf_counter() - t

    def tick(self, step: int) -> None:
        if step == self.warm_step:
            self.t_warm, self.paused_at_warm = time.perf_counter(), self.paused_s

    def seconds(self, now: float) -> float:
        return now - self.t0 - self.paused_s

    def steady_per_step(self, step: int, now: float) -> float | None:
        if self.t_warm is None or step <= self.warm_step:
            return None
        return (now - self.t_warm - (self.paused_s - self.paused_at_warm)) / (step - self.warm_step)


def train(method: Method, dataset: Dataset, budget: Budget, progress: Progress | None = None,
          at_fraction: Callable[[float, int], None] | None = None, validation: Dataset | None = None,
          on_validation: Callable[[int, float], None] | None = None,
          resume: ResumeFile | None = None) -> dict[str, float]:
    """Train ``method`` under ``budget`` (``Method.fit`` documents the hooks); returns the training
    summaries."""
    plan = Plan.of(len(dataset), budget)
    shape = resume_shape(method, dataset, plan)
    saved = resume.load(shape) if resume is not None else None
    obs, act = method.fit_statistics(dataset, saved)
    val = method.normalised(validation) if validation is not None and len(validation) else None
    gen = torch.Generator(device=method.device).manual_seed(method.seed)
    optimiser = Optimiser(method.net, budget, plan.total, net_config(method.config).ema_decay)
    loop = Loop(pos=plan.n)
    if saved is not None:
        loop = restore(method, optimiser, gen, saved, resume)
    curve_steps = {max(1, round(f * plan.total)): f for f in budget.eval_fractions} if at_fraction else {}
    points = validation_points(plan.total, plan.batch, len(val[1]) if val is not None else 0)
    val_every = max(1, plan.total // max(points, 1))
    clock = Clock(saved["seconds"] if saved is not None else 0.0,
                  min(loop.step + 10, loop.step + (plan.total - loop.step) // 5))
    last_save = time.perf_counter()
    method.net.train()
    with compiled_head(method.net, compiles(method, plan.total)):
        # compiled here, or by the caller (Method.steps_as_in)
        compiled = bool(getattr(method.net, "head_compiled", False))
        while loop.step < plan.total:
            idx = loop.next_batch(plan, gen)
            if idx is None:
                continue
            loss = train_step(method, optimiser, obs, act, idx, gen, budget.precision, loop.step, plan.total)
            loop.record(loss)
            clock.tick(loop.step)
            if progress is not None:
                progress(loop.step, plan.total, loop.smooth)
            if val is not None and (loop.step % val_every == 0 or loop.step == plan.total):
                with clock.pause():
                    with averaged(method.net, optimiser.ema):
                        loop.val_loss = method.validation_loss(*val, plan.batch, budget.precision)
                    if on_validation is not None:
                        on_validation(loop.step * plan.batch, loop.val_loss)
            if loop.step in curve_steps and loop.step < plan.total:
                with clock.pause(), evaluating(method.net), averaged(method.net, optimiser.ema):
                    at_fraction(curve_steps[loop.step], loop.step * plan.batch)
            due = resume is not None and time.perf_counter() - last_save >= resume.every_s
            if due and loop.step < plan.total:
                with clock.pause():
                    now = time.perf_counter()
                    save_resume(method, resume, shape, optimiser, gen, loop, clock.seconds(now))
                    last_save = time.perf_counter()
        if resume is not None and (saved is None or int(saved["step"]) < plan.total):
            # the trained weights as they are: a task stopped in its evaluations (hours, for some) goes on
            # without training its last steps again, which on another CPU would round differently and so
            # throw away the evaluations it made
            save_resume(method, resume, shape, optimiser, gen, loop, clock.seconds(time.perf_counter()))
    out = finish(method, optimiser, loop, clock, plan, val is not None)
    return out | {"train/compiled": float(compiled)}


@contextlib.contextmanager
def compiled_head(net: torch.nn.Module, on: bool) -> Iterator[None]:
    """The network's head compiled for training inside (where ``on``), eager again after."""
    if not on:
        yield
        return
    net.compile_head(True)
    try:
        yield
    finally:
        net.compile_head(False)


def resume_shape(method: Method, dataset: Dataset, plan: Plan) -> dict[str, Any]:
    """What a resume file must match: the data, the budget's steps, the model and where it trains."""
    model = stable_hash([method.registry_name, to_dict(method.config), method.arch, method.seed,
                         list(method.obs_shape), method.action_dim, list(method.action_kinds)])
    return {"n": plan.n, "batch": plan.batch, "total": plan.total, "data": dataset.fingerprint,
            "device": method.device.type, "model": model}


def restore(method: Method, optimiser: Optimiser, gen: torch.Generator, saved: dict[str, Any],
            resume: ResumeFile) -> Loop:
    """The weights, optimiser, generator and loop of a resume file; a file that does not load is removed, so
    that the next attempt starts afresh."""
    try:
        method.net.load_state_dict(saved["net"])
        optimiser.restore(saved)
        gen.set_state(saved["gen"])
    except Exception:
        resume.remove()
        raise
    return Loop(saved["step"], saved["last"], saved["smooth"], saved["val_loss"], saved["perm"], saved["pos"])


def train_step(method: Method, optimiser: Optimiser, obs: Any, act: torch.Tensor, idx: torch.Tensor,
               gen: torch.Generator, precision: str, step: int, total: int) -> float:
    """One optimiser step on the batch ``idx``; its loss. bfloat16 autocast wraps the forward pass and loss
    only: the optimiser step stays float32."""
    with autocast(precision, method.device.type):
        loss = method.loss(obs[idx], act[idx], gen)
    if not torch.isfinite(loss):
        raise NonFiniteLoss(f"non-finite training loss {loss.item()} at step {step + 1} of {total}")
    optimiser.step(method.net, loss)
    return loss.item()


def save_resume(method: Method, resume: ResumeFile, shape: dict[str, Any], optimiser: Optimiser,
                gen: torch.Generator, loop: Loop, seconds: float) -> None:
    resume.save(shape, {
        "net": method.net.state_dict(), **optimiser.state(), "gen": gen.get_state(), "perm": loop.perm,
        "pos": loop.pos, "step": loop.step, "last": loop.last, "smooth": loop.smooth,
        "val_loss": loop.val_loss, "seconds": seconds, "act_mean": method.act_mean, "act_std": method.act_std,
        "obs_mean": method.obs_mean, "obs_std": method.obs_std, "extra_state": method.extra_state})


def finish(method: Method, optimiser: Optimiser, loop: Loop, clock: Clock, plan: Plan,
           validated: bool) -> dict[str, float]:
    """The averaged weights in place (where there are), eval mode, and the training summaries."""
    if optimiser.ema is not None:
        method.net.load_state_dict(optimiser.ema.module.state_dict())
    method.net.eval()
    now = time.perf_counter()
    seconds = clock.seconds(now)
    out = {"train/final_loss": loop.last,
           "train/smoothed_loss": float(loop.smooth if loop.smooth is not None else loop.last),
           "train/seconds": seconds, "train/steps": float(loop.step),
           "train/samples": float(loop.step * plan.batch),
           "train/seconds_per_epoch": seconds / max(loop.step / plan.steps_per_epoch, 1e-9)}
    steady = clock.steady_per_step(loop.step, now)
    if steady is not None:
        out["train/steady_seconds_per_epoch"] = steady * plan.steps_per_epoch
    return out | ({"train/val_loss": loop.val_loss} if validated else {})


@contextlib.contextmanager
def evaluating(net: torch.nn.Module) -> Iterator[None]:
    """The network in eval mode inside, back in training mode after."""
    net.eval()
    try:
        yield
    finally:
        net.train()


@contextlib.contextmanager
def averaged(net: torch.nn.Module, ema: Any) -> Iterator[None]:
    """The network with the averaged weights of ``ema`` (an ``AveragedModel``) inside, its own after; nothing
    when ``ema`` is None."""
    if ema is None:
        yield
        return
    own = {k: v.detach().clone() for k, v in net.state_dict().items()}
    net.load_state_dict(ema.module.state_dict())
    try:
        yield
    finally:
        net.load_state_dict(own)


def autocast(precision: str, device_type: str = "cpu") -> contextlib.AbstractContextManager:
    """bfloat16 autocast for ``precision="bfloat16"`` (on the model's device type); a no-op for float32."""
    if precision == "bfloat16":
        return torch.autocast(device_type=device_type, dtype=torch.bfloat16)
    return contextlib.nullcontext()

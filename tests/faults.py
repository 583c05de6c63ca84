"""Fault injection for the executor tests: an installed plug-in (a ``.dist-info`` folder with entry points on
``PYTHONPATH``, as pip would leave it) whose methods kill the process training them, sleep, or lose their
loss to NaN, and a suite ``faults`` on the claw game that grids them. Every worker process (local pool or
Ray) finds them by entry point, as it would a real plug-in."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PLUGIN = '''
"""Methods that fail on purpose (harness's executor tests)."""
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from harness.config import option
from harness.specs import Budget, GridEntry, Suite
from methods.mse import MSE, MSEConfig


@dataclass(frozen=True)
class SlowConfig(MSEConfig):
    """MSE, slowed down."""

    sleep: float = option(0.0, "seconds slept in every training step")


class Slow(MSE):
    """MSE whose every training step also sleeps: a job that takes long enough to be killed in."""

    Config = SlowConfig

    def loss(self, obs, actions, gen):
        time.sleep(self.config.sleep)
        return super().loss(obs, actions, gen)


class KillOnce(MSE):
    """Kills the process training it (SIGKILL) in a training step, the first time each seed is trained."""

    times = 1

    def loss(self, obs, actions, gen):
        name = f"{type(self).__name__}-s{self.seed}"
        log = Path(os.environ["HARNESS_FAULTS_DIR"]) / f"{name}-{os.getpid()}"  # one file per attempt
        attempts = len(list(log.parent.glob(f"{name}-*")))
        if not log.exists() and attempts < self.times:
            log.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return super().loss(obs, actions, gen)


class KillAlways(KillOnce):
    """Kills the process training it every time it is trained."""

    times = 1000


class NaNLoss(MSE):
    """Its loss is NaN."""

    def loss(self, obs, actions, gen):
        return super().loss(obs, actions, gen) * torch.tensor(float("nan"))


BUDGET = Budget(name="smoke", epochs=1, batch_size=32, max_steps=6, max_train_examples=128, n_eval=8, n_seeds=2)
SUITE = Suite("faults", "claw-v0", "fault injection: methods that kill their worker, sleep or diverge",
              (GridEntry.of("mse", ["basic_mlp"]), GridEntry.of("slow", ["basic_mlp"], {"sleep": 0.5}),
               GridEntry.of("kill_once", ["basic_mlp"]), GridEntry.of("kill_always", ["basic_mlp"]),
               GridEntry.of("nan_loss", ["basic_mlp"])),
              (BUDGET,))
'''  # noqa: E501 - the plug-in's source, written out as it is

ENTRY_POINTS = """[harness.methods]
slow = harness_faults:Slow
kill_once = harness_faults:KillOnce
kill_always = harness_faults:KillAlways
nan_loss = harness_faults:NaNLoss

[harness.suites]
faults = harness_faults:SUITE
"""


#: parts of the names of metrics that time something (they differ between two runs of one job)
TIMING = ("seconds", "latency", "_ms", "hz")


def results(metrics: dict[str, float]) -> dict[str, float]:
    """A run's metrics without its timings: what the same job must reproduce bit for bit."""
    return {k: v for k, v in metrics.items() if not any(t in k for t in TIMING)}


def make_site(root: Path) -> Path:
    """The plug-in, as an installed distribution in ``root``; returns ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "harness_faults.py").write_text(textwrap.dedent(PLUGIN))
    info = root / "harness_faults-0.0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: harness-faults\nVersion: 0.0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return root


def environment(site: Path, cwd: Path, faults_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k.startswith("HARNESS_")}
    env.update({"PYTHONPATH": f"{site}:{ROOT}", "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin",
                "HOME": str(cwd), "MPLBACKEND": "Agg", "HARNESS_FAULTS_DIR": str(faults_dir),
                "RAY_USAGE_STATS_ENABLED": "0"})
    return env


def harness(*args: str, cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)


def start_harness(*args: str, cwd: Path, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition, timeout: float, what: str, every: float = 0.5) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(every)
    raise TimeoutError(f"{what}: not within {timeout:.0f} s")

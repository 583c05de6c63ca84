"""Where models train and sample: ``cpu``, ``cuda`` or ``auto`` (``harness run --device``).

The device is recorded with every run (tag ``device``) and is not part of a job's id: the same job on
another device is the same experiment, with numbers equal within floating-point tolerance.
"""

from __future__ import annotations

import functools
import os
import platform
from pathlib import Path

import torch

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(device: str) -> str:
    """``auto``: cuda when PyTorch sees a CUDA device, else cpu; ``cuda`` without one is an error."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.split(":")[0] not in DEVICES[1:]:
        raise ValueError(f"unknown device {device!r}; valid devices: {', '.join(DEVICES)}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device}: PyTorch sees no CUDA device here (torch.cuda.is_available() is "
                         f"False); use cpu or auto")
    return device


def describe_device(device: str) -> str:
    """The device with its hardware name, as runs record it (e.g. 'cuda (NVIDIA H100)', 'cpu')."""
    d = torch.device(resolve_device(device))
    return f"cuda ({torch.cuda.get_device_name(d)})" if d.type == "cuda" else "cpu"


@functools.lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one), as runs record it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def compute_tags() -> dict[str, str]:
    """What a run's timings depend on beside its device: the CPU model and torch's thread count."""
    return {"cpu_model": cpu_model(), "threads": str(torch.get_num_threads())}


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity: a cluster's cpuset or ``taskset``), else all."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def worker_threads(threads: int) -> None:
    """A worker process's initializer: ``threads`` torch threads (a pool of workers shares the cores)."""
    torch.set_num_threads(threads)

"""The training precision of a run: float32 (every budget's), or bfloat16 where the hardware computes it.

Every budget trains in float32, the paper's numerics, on any CPU or GPU. bfloat16 autocast
(``Budget.precision``) is an opt-in: ``harness run --precision bfloat16``, or ``--precision auto``, which
picks bfloat16 only where the hardware computes it natively (:func:`native_bfloat16`): a CUDA device with
bfloat16 support, or a CPU with AMX-BF16 or AVX512-BF16. Elsewhere bfloat16 is emulated, many times
slower than float32 (:data:`EMULATED_SLOWDOWN`), and ``harness run`` refuses it unless told
``--allow-slow-precision``. The precision is a budget field, so part of a job's resolved config and id.
"""

from __future__ import annotations

from pathlib import Path

from harness.specs import PRECISIONS

#: what ``harness run --precision`` accepts ("": the budget's)
CHOICES = ("auto", *PRECISIONS)

#: the /proc/cpuinfo flags of a CPU that computes bfloat16 natively (Linux's names for AMX-BF16, AVX512-BF16)
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")

#: a mlp_sieve training step (kitchen shapes, batch 512, one thread) on an AMD EPYC with AVX2 and no
#: native bfloat16, torch 2.13: mse 33.9 ms in float32 against 664 ms under bfloat16 autocast (19.6x),
#: diffusion_bc 40.5 against 606 ms (15x); benchmarks/test_training_speed.py measures every architecture
#: on any machine (there, the same CPU: 13-22x for the MLPs, 5-7x for the transformer)
EMULATED_SLOWDOWN = ("about 20x slower than float32 (a mlp_sieve mse training step, batch 512, one thread: "
                     "34 ms in float32, 664 ms in bfloat16; measured on an AVX2 CPU without native bfloat16)")


def cpu_flags(cpuinfo: str | None = None) -> frozenset[str]:
    """The CPU's feature flags: the ``flags`` line of ``cpuinfo`` (default: /proc/cpuinfo; none where it
    cannot be read, e.g. off Linux)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return frozenset()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return frozenset(value.split())
    return frozenset()


def cpu_native_bfloat16(flags: frozenset[str] | None = None) -> bool:
    """Whether the CPU computes bfloat16 natively: AMX-BF16 or AVX512-BF16 among its flags (``flags``, default
    :func:`cpu_flags`)."""
    return bool(set(NATIVE_BF16_FLAGS) & (cpu_flags() if flags is None else flags))


def native_bfloat16(device: str) -> bool:
    """Whether ``device`` (a resolved device: cpu, cuda, cuda:N) computes bfloat16 natively: a CUDA device
    for which ``torch.cuda.is_bf16_supported(including_emulation=False)`` (compute capability 8.0 or more,
    or ROCm), or a CPU for which :func:`cpu_native_bfloat16`."""
    if device.startswith("cuda"):
        import torch

        if torch.device(device).index is None:  # the current CUDA device
            return bool(torch.cuda.is_bf16_supported(including_emulation=False))
        with torch.cuda.device(torch.device(device)):
            return bool(torch.cuda.is_bf16_supported(including_emulation=False))
    return cpu_native_bfloat16()


def resolve_precision(choice: str, device: str) -> str:
    """``harness run --precision``: ``auto`` is bfloat16 where ``device`` computes it natively, else float32;
    float32 and bfloat16 are themselves."""
    if choice not in CHOICES:
        raise ValueError(f"--precision: {choice!r} is not a precision; valid: {', '.join(CHOICES)}")
    if choice == "auto":
        return "bfloat16" if native_bfloat16(device) else "float32"
    return choice


def slow_precision(precisions: set[str], device: str) -> str | None:
    """Why training in ``precisions`` on ``device`` would be emulated (one line), or None where it would not
    (float32 only, or a device that computes bfloat16 natively)."""
    if "bfloat16" not in precisions or native_bfloat16(device):
        return None
    if device.startswith("cuda"):
        return (f"bfloat16 training on {device}: this CUDA device does not compute bfloat16 natively "
                "(torch.cuda.is_bf16_supported(including_emulation=False) is False)")
    return (f"bfloat16 training on this CPU: it has no native bfloat16 (neither of the flags "
            f"{', '.join(NATIVE_BF16_FLAGS)} in /proc/cpuinfo), so bfloat16 is emulated, {EMULATED_SLOWDOWN}")

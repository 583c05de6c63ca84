"""Demonstrations are the same bytes on every CPU: the generators' fingerprints under other BLAS kernels,
SIMD dispatch, libm variants and thread counts, and pinned in the repository.

The pinned values were computed on an AMD EPYC (Zen 3: AVX2 and FMA, no AVX-512); CI runs this on
whichever CPU it lands on (Intel Xeon with AVX-512 and AMX on some machines), so a pass there is the
check that the bytes are the same on both families.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT
from tests.portable_probe import fingerprints

#: the small sets of tests/portable_probe.py (kitchen-demo-3, claw-1, gridworld-1, aim-scripted-2,
#: timing-random-2)
PINNED = {
    "claw": "047f050c2127",
    "claw-validation": "43048433698a",
    "gridworld": "44871b7d827f",
    "aim": "2cd8b44cac3c",
    "kitchen": "06a792d4894d",
    "timing": "2e65ce1e1291",
}

x86_64 = pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                            reason="the pinned bytes are x86-64's: MuJoCo promises identical results per "
                                   "architecture")


def _numpy_dispatch() -> str:
    """Every SIMD target NumPy dispatches to on this CPU, to switch off (its baseline cannot be)."""
    core = np._core._multiarray_umath
    return " ".join(f for f in core.__cpu_dispatch__ if core.__cpu_features__.get(f))


def _builds() -> dict[str, tuple[dict[str, str], int]]:
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    two = {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2"}
    return {
        "default": ({}, 1),
        **{f"OPENBLAS_CORETYPE={k}": ({"OPENBLAS_CORETYPE": k}, 1)
           for k in ("Sandybridge", "Prescott", "Haswell")},
        "NPY_DISABLE_CPU_FEATURES (every "
        "dispatched target)": ({"NPY_DISABLE_CPU_FEATURES": _numpy_dispatch()}, 1),
        "1 thread, 1 worker": (one, 1),
        "2 threads, 2 workers": (two, 2),
    }


def _probe(extra: dict[str, str], workers: int) -> dict:
    env = dict(os.environ)
    if "OPENBLAS_CORETYPE" in extra:  # a machine's own OPENBLAS_CORETYPE goes with an L2 size for its kernel
        env.pop("OPENBLAS_L2_SIZE", None)
    env.update(extra)
    out = subprocess.run([sys.executable, "-m", "tests.portable_probe", "--workers", str(workers)], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.ci
@x86_64
def test_one_fingerprint_under_every_build_environment():
    builds = _builds()
    with ThreadPoolExecutor(2) as pool:
        seen = dict(zip(builds, pool.map(lambda b: _probe(*b), builds.values()), strict=True))
    table = {name: r["fingerprints"] for name, r in seen.items()}
    # the BLAS kernel each build ran on, so that a change of kernel is seen to have happened
    kernels = {name: r["machine"]["blas"] for name, r in seen.items()}
    assert kernels["OPENBLAS_CORETYPE=Prescott"] != kernels["default"], kernels
    distinct = {json.dumps(v, sort_keys=True) for v in table.values()}
    assert len(distinct) == 1, json.dumps(table, indent=1)


@pytest.mark.slow
@pytest.mark.ci
@x86_64
def test_generators_beside_mujoco_do_not_use_libm_variants():
    """glibc picks its sin/cos/exp/atan by the CPU's FMA support; with FMA hidden the generators that do not
    run MuJoCo (claw, grid world, aim, timing) give the same bytes. The kitchen's differ: MuJoCo's own
    kinematics calls libm's sin and cos at every step (measured: the simulator alone, fed fixed actions,
    changes; NumPy's normal draws do not), which a generator cannot change; every CPU with FMA (Intel since
    2013, AMD since 2012) runs the same variant."""
    r = _probe({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-FMA4"}, 1)
    got = {k: v for k, v in r["fingerprints"].items() if k != "kitchen"}
    assert got == {k: v for k, v in PINNED.items() if k != "kitchen"}


@x86_64
def test_fingerprints_are_the_pinned_ones():
    """The same bytes as on the machine that pinned them (an AMD EPYC without AVX-512): a failure on another
    CPU means a generator depends on it; a failure after a change of a generator means its version must be
    bumped and these values updated (with the old datasets then no longer comparable)."""
    assert fingerprints() == PINNED


@pytest.mark.slow
@pytest.mark.ci
@x86_64
def test_mujoco_and_libm_carry_no_cpu_dispatch():
    """What cannot be run here (an AVX-512 CPU) is checked in the machine code: MuJoCo's library has no
    AVX-512 instruction, no cpuid (so no dispatch of its own) and no FMA, and the libm it calls has no AVX-512
    variant; so every x86-64 CPU with AVX2 and FMA runs the same instructions for the simulator."""
    import shutil

    import mujoco

    if shutil.which("objdump") is None:
        pytest.skip("objdump (binutils) is not installed")
    lib = next(p for p in Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    code = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(lib)], capture_output=True, text=True,
                          check=True).stdout
    assert "%zmm" not in code and "cpuid" not in code and "vfmadd" not in code
    needed = subprocess.run(["objdump", "-p", str(lib)], capture_output=True, text=True, check=True).stdout
    libm = next(line.split()[-1] for line in needed.splitlines() if "NEEDED" in line and "libm.so" in line)
    path = subprocess.run(["ldd", str(lib)], capture_output=True, text=True, check=True).stdout
    libm_path = next(line.split("=>")[1].split()[0] for line in path.splitlines() if libm in line)
    assert "%zmm" not in subprocess.run(["objdump", "-d", "--no-show-raw-insn", libm_path],
                                        capture_output=True, text=True, check=True).stdout

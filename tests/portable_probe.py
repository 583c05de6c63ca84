"""Fingerprints of a small demonstration set from every generator, printed as one JSON object.

Run as ``python -m tests.portable_probe [--workers N]`` from the repository root; the tests in
``tests/unit/test_portable_data.py`` run it under other BLAS kernels, SIMD dispatch, libm variants and
thread counts and compare what it prints.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

#: the small sets: big enough that every generator's code paths run (the kitchen: every skill of 3 orders)
KITCHEN = {"n_demos": 3, "seed": 3}
AIM = {"n_tuples": 480, "seed": 3}
CLAW = {"n_demos": 3000, "seed": 3}
GRIDWORLD = {"n_episodes": 500, "seed": 3}


def fingerprints(workers: int = 1) -> dict[str, str]:
    from envs.aim import dataset as aim_dataset
    from envs.claw.env import ClawEnv
    from envs.gridworld.env import GridWorld
    from envs.kitchen import dataset as kitchen_dataset
    from envs.timing.env import KitchenTimingEnv
    from harness.api import fingerprint

    def of(arrays: dict[str, np.ndarray], version: str) -> str:
        return fingerprint(*(arrays[k] for k in sorted(arrays)), salt=version)

    claw = ClawEnv(**CLAW)
    kitchen, _ = kitchen_dataset.generate(**KITCHEN, workers=workers)
    from envs.kitchen.demonstrator import GENERATOR_VERSION as kitchen_version

    return {
        "claw": claw.demonstrations().fingerprint,
        "claw-validation": claw.validation().fingerprint,
        "gridworld": GridWorld(**GRIDWORLD).demonstrations().fingerprint,
        "aim": of(aim_dataset.generate(**AIM), aim_dataset.GENERATOR_VERSION),
        "kitchen": of(kitchen, kitchen_version),
        "timing": KitchenTimingEnv().demonstrations().fingerprint,
    }


def machine() -> dict[str, str]:
    """What the fingerprints may depend on: the CPU, its NumPy dispatch and BLAS kernel, the library
    versions."""
    import mujoco
    from threadpoolctl import threadpool_info

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    core = np._core._multiarray_umath  # NumPy's own record of what it dispatches to
    blas = [f"{i.get('internal_api')} {i.get('architecture')} threads={i.get('num_threads')}"
            for i in threadpool_info() if i.get("user_api") == "blas"]
    return {"cpu": cpu,
            "numpy_dispatch": " ".join(f for f in core.__cpu_dispatch__ if core.__cpu_features__.get(f)),
            "blas": "; ".join(blas), "numpy": np.__version__, "mujoco": mujoco.__version__,
            "env": " ".join(f"{k}={os.environ[k]}" for k in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES",
                                                              "GLIBC_TUNABLES", "OMP_NUM_THREADS")
                            if k in os.environ)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workers", type=int, default=1, help="worker processes of the kitchen generator")
    args = parser.parse_args()
    print(json.dumps({"fingerprints": fingerprints(args.workers), "machine": machine()}))

"""Arithmetic whose result is the same on every x86-64 CPU: for the generators of demonstration sets.

A dataset is the benchmark's input, so a generator must give the same bytes on every machine. Two
kinds of NumPy call do not: linear algebra (``@``, ``np.linalg``, ``np.dot``, ``np.linalg.norm``)
goes through OpenBLAS, which picks its kernels (and so its summation order and use of FMA) by the
CPU it finds; and the transcendental ufuncs (``np.sin``, ``np.exp``, ...) have other
implementations on AVX-512 CPUs, while the libm behind ``math`` picks its variant by the CPU's FMA
support. Elementwise ``+ - * /`` and ``sqrt`` are correctly rounded in IEEE arithmetic and so the
same everywhere; so are MuJoCo's own ``mju_*`` routines, which are compiled code with no dispatch on
the CPU. What a generator needs beyond those is here:

- :func:`sin`, :func:`cos`, :func:`atan`, :func:`atan2`: scalars through mpmath, pure-Python integer
  arithmetic, rounded to the nearest float64;
- :func:`norm`, :func:`matmul`, :func:`matvec`: small dense products by MuJoCo's routines.

``tests/unit/test_portable_data.py`` builds datasets under other BLAS kernels, SIMD dispatch, libm
variants and thread counts and requires one fingerprint.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np

_CTX = mpmath.MPContext()  # a private context: 53-bit precision whatever other code sets on mpmath.mp
_CTX.prec = 53


def sin(x: float) -> float:
    return float(_CTX.sin(_CTX.mpf(float(x))))


def cos(x: float) -> float:
    return float(_CTX.cos(_CTX.mpf(float(x))))


def atan(x: float) -> float:
    return float(_CTX.atan(_CTX.mpf(float(x))))


def atan2(y: float, x: float) -> float:
    return float(_CTX.atan2(_CTX.mpf(float(y)), _CTX.mpf(float(x))))


def norm(v: np.ndarray) -> float:
    """The Euclidean norm of a vector (any length), its squares summed in MuJoCo's fixed order."""
    import mujoco  # imported on first use: the claw and aim need no simulator loaded

    v = np.ascontiguousarray(v, dtype=np.float64).ravel()
    return math.sqrt(mujoco.mju_dot(v, v)) if v.size else 0.0


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for 2-d float64 matrices."""
    import mujoco

    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[0]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not multiply")
    out = np.zeros((a.shape[0], b.shape[1]))
    mujoco.mju_mulMatMat(out, a, b)
    return out


def matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``a @ v`` for a 2-d float64 matrix and a vector."""
    return matmul(a, np.reshape(v, (-1, 1))).ravel()

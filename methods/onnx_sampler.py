"""The MLP-sieve diffusion sampler as one ONNX Runtime graph: every denoising step unrolled.

At batch 1 the eager sampler's time is PyTorch's per-operator overhead (about 17 operators a
step, a few microseconds each), not arithmetic. ONNX Runtime runs a whole unrolled chain of
T (+ M) steps in one call with well under a microsecond per elementwise node, and its Gemm
prepacks the constant weights. The graph computes exactly what ``SieveDenoiser.eps`` and the
sampler's update compute, in float32, from the same folded weights; the noise comes from the
caller's torch generator in the eager loop's order, so a seed gives the same samples within
float tolerance (tests/unit/test_fast_sampling.py).

Used on the CPU for the methods that use the plain noise prediction (diffusion_bc, -x, -kde;
CFG mixes two predictions and stays eager, as do the other architectures), up to ``MAX_ROWS``
rows a call. ``HARNESS_ONNX=0`` turns it off.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from methods.nets import SieveDenoiser

#: the most rows (observations x samples) a call runs through the graph: above it PyTorch's eager loop is as
#: fast or faster (docs/benchmarks.md)
MAX_ROWS = 256

#: calls of at most this many rows run on one ONNX Runtime thread whatever torch's thread count: below it a
#: second thread's hand-off costs more than it saves (diffusion_bc T=50, kitchen shapes, median ms, one
#: thread against two: 5.0 / 20.5 at 1 row, 7.8 / 9.9 at 8, 20.3 / 37.6 at 32, 54.5 / 37.1 at 64, 77.9 / 53.3
#: at 100)
SINGLE_THREAD_ROWS = 32

#: a denoising step of the plan: (the model's tau, eps_coef, inv_sqrt_alpha, sigma); sigma 0 adds no noise
Step = tuple[int, float, float, float]


def enabled() -> bool:
    """Whether the ONNX Runtime path may be used (it is unless ``HARNESS_ONNX=0``, or onnxruntime is
    absent)."""
    return os.environ.get("HARNESS_ONNX", "1") != "0" and _installed()


@functools.cache
def _installed() -> bool:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


class SieveGraph:
    """One sampling plan of one ``SieveDenoiser`` as an ONNX Runtime session:
    ``run(c, a, noise) -> a_0`` with c the per-row context (b, H), a the initial noise (b, d) and
    noise (n_noisy, b, d) the standard-normal draws of the steps that add noise, in order."""

    def __init__(self, den: SieveDenoiser, plan: Sequence[Step], slope: float) -> None:
        from onnx import TensorProto, helper, numpy_helper

        h = den.split[0]
        d = den.raw_w.shape[0]
        inits: list = []
        nodes: list = []

        def const(name: str, value: torch.Tensor | np.ndarray | float) -> str:
            arr = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
            inits.append(numpy_helper.from_array(np.ascontiguousarray(arr, dtype=np.float32), name))
            return name

        def node(op: str, inputs: list[str], output: str, **attrs) -> str:
            nodes.append(helper.make_node(op, inputs, [output], **attrs))
            return output

        # both products of the action (raw inputs of layers 2, 3 and out; the action embedding) as one Gemm
        const("w_a", torch.cat([den.raw_w, den.a1_w], dim=1))
        const("w_l1", den.l1_w)
        for j, w in enumerate(den.h_w):
            const(f"w_h{j}", w)
        const("res", den.res)
        inits.append(numpy_helper.from_array(np.array([h, h, d, den.a1_w.shape[1]], np.int64), "split"))
        a, n_noisy, defined = "a0", 0, set()
        for i, (tau, eps_coef, inv_sqrt_alpha, sigma) in enumerate(plan):
            p = f"s{i}_"
            if tau not in defined:
                defined.add(tau)
                const(f"b_a{tau}", torch.cat([den.raw_t[tau], den.a1_b]))
                const(f"l1_t{tau}", den.l1_t[tau])
            node("Gemm", [a, "w_a", f"b_a{tau}"], p + "raw")
            nodes.append(helper.make_node("Split", [p + "raw", "split"],
                                          [p + "r2", p + "r3", p + "ro", p + "x0"], axis=1))
            x = node("LeakyRelu", [p + "x0"], p + "x", alpha=slope)
            z = node("Add", [node("Gemm", [x, "w_l1", "c"], p + "z1"), f"l1_t{tau}"], p + "z1t")
            hid = node("Gelu", [z], p + "h1")
            for j, r in enumerate((p + "r2", p + "r3")):
                g = node("Gelu", [node("Gemm", [hid, f"w_h{j}", r], p + f"z{j + 2}")], p + f"g{j + 2}")
                hid = node("Mul", [node("Add", [hid, g], p + f"s{j + 2}"), "res"], p + f"h{j + 2}")
            # (a - eps_coef eps) inv_sqrt_alpha, with -eps_coef inv_sqrt_alpha in the Gemm's alpha and beta
            k = -eps_coef * inv_sqrt_alpha
            eps = node("Gemm", [hid, "w_h2", p + "ro"], p + "eps", alpha=k, beta=k)
            a = node("Add", [node("Mul", [a, const(p + "isa", inv_sqrt_alpha)], p + "as"), eps], p + "a")
            if sigma > 0:
                inits.append(numpy_helper.from_array(np.array(n_noisy, np.int64), p + "idx"))
                noise = node("Gather", ["noise", p + "idx"], p + "z", axis=0)
                a = node("Add", [a, node("Mul", [noise, const(p + "sigma", sigma)], p + "zs")], p + "an")
                n_noisy += 1
        nodes.append(helper.make_node("Identity", [a], ["out"]))
        graph = helper.make_graph(
            nodes, "sieve_sampler",
            [helper.make_tensor_value_info("c", TensorProto.FLOAT, ["b", h]),
             helper.make_tensor_value_info("a0", TensorProto.FLOAT, ["b", d]),
             helper.make_tensor_value_info("noise", TensorProto.FLOAT, [max(n_noisy, 1), "b", d])],
            [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["b", d])], inits)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])
        self._model = model.SerializeToString()
        self._sessions: dict[int, object] = {}
        self.n_noisy = n_noisy

    def session(self, rows: int):
        """The session for a call of ``rows`` rows: one intra-op thread up to ``SINGLE_THREAD_ROWS`` rows
        (a second thread only adds its hand-off there), torch's thread count above; each built once."""
        import onnxruntime as ort

        threads = 1 if rows <= SINGLE_THREAD_ROWS else torch.get_num_threads()
        if threads not in self._sessions:
            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
            options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            self._sessions[threads] = ort.InferenceSession(self._model, options,
                                                           providers=["CPUExecutionProvider"])
        return self._sessions[threads]

    def run(self, c: torch.Tensor, a: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        feeds = {"c": c.detach().cpu().numpy(), "a0": a.cpu().numpy(), "noise": noise.cpu().numpy()}
        return torch.from_numpy(self.session(len(c)).run(None, feeds)[0])

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


@pytest.fixture(scope="module")
def one_thread():
    """One thread for torch, ONNX Runtime and numpy's BLAS: a job's share of the cores in a grid (restored
    afterwards)."""
    import torch
    from threadpoolctl import threadpool_limits

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    with threadpool_limits(1):
        yield
    torch.set_num_threads(threads)


def pytest_terminal_summary(terminalreporter, config):
    """Per-action sampling time of each method, in ms and Hz, and its ratio to mse measured in this run."""
    session = getattr(config, "_benchmarksession", None)
    if session is None or not session.benchmarks:
        return
    rollouts = [b for b in session.benchmarks if b.name.startswith("test_kitchen_rollouts")]
    if rollouts:
        _rollout_summary(terminalreporter, rollouts)
    metrics = [b for b in session.benchmarks if b.fullname.startswith("benchmarks/test_kitchen_metrics")]
    if metrics:
        _metrics_summary(terminalreporter, metrics)
    steps = [b for b in session.benchmarks if b.name.startswith("test_training_samples_per_second")]
    if steps:
        _transformer_summary(terminalreporter, steps)
    walls = {b.extra_info["case"]: b.extra_info["wall_s"] for b in session.benchmarks
             if b.name.startswith("test_grid_wall_time") and "wall_s" in b.extra_info}
    if walls:
        terminalreporter.write_sep("-",
                                   "one grid's wall time per executor (speed-up over local-1 in this run)")
        for case, wall in walls.items():
            ratio = f"  x{walls['local-1'] / wall:.2f}" if "local-1" in walls else ""
            terminalreporter.write_line(f"{case:8s} {wall:8.1f} s{ratio}")
    training = [b for b in session.benchmarks if b.name.startswith("test_training_samples_per_second")]
    if training:
        _training_summary(terminalreporter, training)
    paths = {b.name: b.stats.mean for b in session.benchmarks
             if b.stats is not None and b.name.startswith("test_diffusion_sampler_fast_against_previous")}
    if paths:
        terminalreporter.write_sep("-", "diffusion_bc T=50 mlp_sieve: fast path against the previous sampler")
        for batch in (1, 100):
            t = {p: paths.get(f"test_diffusion_sampler_fast_against_previous[{p}-{batch}]")
                 for p in ("fast", "eager", "previous", "official", "floor")}
            if not t["fast"]:
                continue
            line = f"batch {batch:3d}: fast {t['fast'] * 1e3:7.2f} ms"
            for p in ("eager", "previous", "official"):
                if t[p]:
                    line += f"  {p} {t[p] * 1e3:7.2f} ms (x{t[p] / t['fast']:.2f})"
            if t["floor"]:
                line += f"  floor {t['floor'] * 1e3:6.2f} ms (fast/floor {t['fast'] / t['floor']:.2f})"
            terminalreporter.write_line(line)
    means = {b.name: b.stats.mean for b in session.benchmarks
             if b.stats is not None and b.name.startswith("test_sampling_time_per_action")}
    if not means:
        return
    base = next((v for k, v in means.items() if "[mse]" in k), None)
    terminalreporter.write_sep("-", "sampling time per action, batch 1 (ratio to mse in this run)")
    for name, mean in sorted(means.items(), key=lambda kv: kv[1]):
        ratio = f"{mean / base:8.1f}x" if base else ""
        terminalreporter.write_line(f"{name:55s} {mean * 1e3:10.2f} ms {1 / mean:10.1f} Hz {ratio}")


def _training_summary(terminalreporter, benches):
    """Per method and architecture: ms per step and samples/s in float32 and bfloat16 side by side, the
    bfloat16 step's time over float32's, and (in the heading) the CPU and whether it computes bfloat16
    natively."""
    by = {b.name: b.extra_info for b in benches}
    some = next(iter(by.values()))
    native = "yes" if some.get("cpu_native_bfloat16") else "no (emulated)"
    terminalreporter.write_sep("-", "training step at the paper's batch, one thread, on "
                                    f"{some.get('cpu_model', '?')}; native bfloat16 (AMX-BF16 or "
                                    f"AVX512-BF16): {native}")
    for name, info in sorted(by.items()):
        if info.get("precision") != "float32":
            continue
        # the same case in bfloat16: its name with the precision parameter swapped
        bf = next((i for n, i in by.items() if i.get("precision") == "bfloat16"
                   and n.replace("bfloat16", "float32") == name), None)
        case = name.split("[", 1)[1].rstrip("]").replace("-float32", "")
        line = (f"{case:36s} batch {info['batch']:5d}  float32 {info['ms_per_step']:7.1f} ms "
                f"({info['samples_per_second']:6.0f}/s)")
        if bf:
            line += (f"  bfloat16 {bf['ms_per_step']:7.1f} ms ({bf['samples_per_second']:6.0f}/s, "
                     f"{int(bf.get('steps', 0))} steps)  bfloat16/float32 "
                     f"x{bf['ms_per_step'] / info['ms_per_step']:.2f}")
        terminalreporter.write_line(line)


def _rollout_summary(terminalreporter, benches):
    """Per stepping mode: zero-policy and diffusion wall times and the policy's share of the latter."""
    walls = {b.name: b.stats.mean for b in benches if b.stats is not None}
    terminalreporter.write_sep("-", "100 kitchen rollouts x 280 steps: wall time and the policy's share")
    for mode in ("in-process", "2-processes"):
        zero = next((v for k, v in walls.items() if f"[zero-{mode}]" in k), None)
        diff = next((v for k, v in walls.items() if f"[diffusion_bc-{mode}]" in k), None)
        if zero and diff:
            terminalreporter.write_line(f"{mode:12s} zero policy {zero:7.1f} s   diffusion_bc "
                                        f"{diff:7.1f} s   policy share {(diff - zero) / diff:6.1%}")


def _metrics_summary(terminalreporter, benches):
    """The kitchen metrics of one evaluation, density/coverage against prdc, the protocol's error."""
    by = {b.name: b for b in benches if b.stats is not None}
    terminalreporter.write_sep("-",
                               "kitchen metrics (one 100-rollout evaluation against every demonstration)")
    one = by.get("test_kitchen_metrics_of_one_evaluation")
    if one:
        parts = ", ".join(f"{k.split('/')[1]} {v:.1f} s" for k, v in one.extra_info.items()
                          if k.startswith("metrics/") and k != "metrics/seconds")
        terminalreporter.write_line(f"all metrics: {one.stats.mean:.1f} s ({one.extra_info['n_fake']} "
                                    f"rollout x {one.extra_info['n_real']} demonstration states; {parts})")
    p, h = (by.get("test_density_coverage_against_prdc[prdc]"),
            by.get("test_density_coverage_against_prdc[harness]"))
    if p and h:
        same = ((p.extra_info["density"], p.extra_info["coverage"])
                == (h.extra_info["density"], h.extra_info["coverage"]))
        terminalreporter.write_line(
            f"density/coverage at {p.extra_info['n_real']} real x {p.extra_info['n_fake']} fake: prdc "
            f"{p.stats.mean:.1f} s, harness {h.stats.mean:.2f} s ({p.stats.mean / h.stats.mean:.0f}x "
            f"faster); values {'equal' if same else 'DIFFER'}: {h.extra_info['density']:.4f} / "
            f"{h.extra_info['coverage']:.4f}")
    e = by.get("test_state_wasserstein_protocol_error")
    if e:
        x = e.extra_info
        terminalreporter.write_line(
            f"state W at {x['size']} x {x['size']}: exact {x['exact']:.4f} ({e.stats.mean:.0f} s), protocol "
            f"{x['protocol']:.4f} +- {x['protocol_sd']:.4f} (relative error {x['relative_error']:+.1%})")


def _transformer_summary(terminalreporter, benchmarks) -> None:
    """Each transformer case's training time per sample (batch 1024) against the MLP sieve's (batch 512), same
    method, precision and optimiser, measured in this run."""
    info = [b.extra_info for b in benchmarks if "us_per_sample" in b.extra_info]
    sieve = {(i["method"], i["precision"], i["optimizer"]): i["us_per_sample"] for i in info
             if i["arch"] == "mlp_sieve"}
    rows = [(i, sieve.get((i["method"], i["precision"], i["optimizer"]))) for i in info
            if i["arch"] == "transformer"]
    if not any(base for _, base in rows):
        return
    terminalreporter.write_sep("-", "transformer training time per sample against the MLP sieve's (this run)")
    for i, base in rows:
        if base:
            terminalreporter.write_line(
                f"{i['method']:<13} {i['precision']:<9} optimizer={i['optimizer']:<6} "
                f"attention={i['attention']:<9} {i['us_per_sample']:8.1f} us/sample  sieve {base:8.1f}  "
                f"x{i['us_per_sample'] / base:.2f}")

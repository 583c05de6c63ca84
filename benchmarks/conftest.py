import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def pytest_terminal_summary(terminalreporter, config):
    """Per-action sampling time of each method, in ms and Hz, and its ratio to mse measured in this run."""
    session = getattr(config, "_benchmarksession", None)
    if session is None or not session.benchmarks:
        return
    rollouts = [b for b in session.benchmarks if b.name.startswith("test_kitchen_rollouts")]
    if rollouts:
        _rollout_summary(terminalreporter, rollouts)
    means = {b.name: b.stats.mean for b in session.benchmarks
             if b.stats is not None and not b.name.startswith("test_kitchen_rollouts")}
    if not means:
        return
    base = next((v for k, v in means.items() if "[mse]" in k), None)
    terminalreporter.write_sep("-", "sampling time per action, batch 1 (ratio to mse in this run)")
    for name, mean in sorted(means.items(), key=lambda kv: kv[1]):
        ratio = f"{mean / base:8.1f}x" if base else ""
        terminalreporter.write_line(f"{name:55s} {mean * 1e3:10.2f} ms {1 / mean:10.1f} Hz {ratio}")


def _rollout_summary(terminalreporter, benches):
    """Per stepping mode: zero-policy and diffusion wall times and the policy's share of the latter."""
    walls = {b.name: b.stats.mean for b in benches if b.stats is not None}
    terminalreporter.write_sep("-", "100 kitchen rollouts x 280 steps: wall time and the policy's share")
    for mode in ("in-process", "2-processes"):
        zero = next((v for k, v in walls.items() if f"[zero-{mode}]" in k), None)
        diff = next((v for k, v in walls.items() if f"[diffusion_bc-{mode}]" in k), None)
        if zero and diff:
            terminalreporter.write_line(f"{mode:12s} zero policy {zero:7.1f} s   diffusion_bc {diff:7.1f} s   "
                                        f"policy share {(diff - zero) / diff:6.1%}")

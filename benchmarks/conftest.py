import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def pytest_terminal_summary(terminalreporter, config):
    """Per-action sampling time of each method, in ms and Hz, and its ratio to mse measured in this run."""
    session = getattr(config, "_benchmarksession", None)
    if session is None or not session.benchmarks:
        return
    means = {b.name: b.stats.mean for b in session.benchmarks if b.stats is not None}
    base = next((v for k, v in means.items() if "[mse]" in k), None)
    terminalreporter.write_sep("-", "sampling time per action, batch 1 (ratio to mse in this run)")
    for name, mean in sorted(means.items(), key=lambda kv: kv[1]):
        ratio = f"{mean / base:8.1f}x" if base else ""
        terminalreporter.write_line(f"{name:55s} {mean * 1e3:10.2f} ms {1 / mean:10.1f} Hz {ratio}")

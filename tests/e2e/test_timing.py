"""The timing suite: every kitchen cell timed on this device, the table beside the paper's times."""

import time

import numpy as np

from envs.timing.env import WARMUP_CALLS, KitchenTimingEnv
from envs.timing.report import paper_name
from harness.api import Policy
from harness.protocol import expand
from harness.registry import SUITES
from harness.tracking import Tracker
from tests.e2e.test_claw_pipeline import harness


class Sleepy(Policy):
    """A policy that takes ``ms`` per call and counts its calls."""

    def __init__(self, ms):
        self.ms, self.calls = ms, 0

    def sample(self, obs, n=1, seed=None):
        self.calls += 1
        assert obs.shape == (1, 2, 30)
        time.sleep(self.ms / 1e3)
        return np.zeros((1, n, 9), dtype=np.float32)


def test_sampling_time_is_measured_per_call_after_the_warm_up(tmp_path):
    env = KitchenTimingEnv()
    slow, fast = Sleepy(20), Sleepy(0)
    m_slow = env.evaluate(slow, 6, 0, tmp_path / "a")
    m_fast = env.evaluate(fast, 6, 0, tmp_path / "b")
    assert slow.calls == 6 + WARMUP_CALLS
    assert m_slow["sampling_ms"] >= 20 > m_fast["sampling_ms"]
    assert abs(m_slow["max_hz"] - 1000 / m_slow["sampling_ms"]) < 1e-9
    assert (tmp_path / "a" / "timing.json").is_file()
    assert len(env.demonstrations()) == 130_876  # an epoch is a kitchen epoch


def test_paper_names_of_the_samplers():
    assert paper_name("mse", "{}", 50) == "mse"
    assert paper_name("diffusion_bc", "{}", 50) == "diffusion_bc_T50"
    assert paper_name("diffusion_x", "{}", 50) == "diffusion_x_T50_M8"
    assert paper_name("diffusion_kde", "{}", 50) == "diffusion_kde_T50_100samples"
    assert paper_name("diffusion_x", '{"M": 16}', 20) == "diffusion_x_T20_M16"


def test_timing_suite_runs_and_renders_beside_the_paper(workdir):
    jobs = expand(SUITES.get("timing"), "smoke")
    assert {(j.method, j.arch) for j in jobs} >= {("mse", "mlp_sieve"), ("diffusion_kde", "basic_mlp"),
                                                  ("ebm_dfo", "mlp_sieve"), ("kmeans", "transformer")}
    # a part of the grid (its whole expansion is checked above): a plain method, a shared training with
    # two samplers, the energy model, on two architectures
    part = ("--methods", "mse,diffusion_bc,diffusion_x,ebm_dfo", "--archs", "mlp_sieve,transformer")
    run = harness("run", "--suite", "timing", "--budget", "smoke", *part, "--workers", "2", cwd=workdir)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "7 finished, 0 failed" in run.stdout
    runs = Tracker("sqlite:///" + str(workdir / "results" / "mlflow.db")).runs("timing")
    for r in runs:
        assert r.metrics["sampling_ms"] > 0 and r.metrics["train/seconds_per_epoch"] > 0
        assert r.tags["cpu_model"] and int(r.tags["threads"]) >= 1 and r.tags["device"] == "cpu"
    rep = harness("report", cwd=workdir)
    assert rep.returncode == 0, rep.stderr[-3000:]
    md = (workdir / "reports/timing/smoke/timing.md").read_text()
    assert (workdir / "reports/timing/smoke/timing.tex").is_file()
    assert len([line for line in md.splitlines() if line.startswith("| mlp_sieve |")]) == 4
    assert len([line for line in md.splitlines() if line.startswith("| transformer |")]) == 3
    # the paper's CPU and V100 columns beside this device's: mse on the sieve (7.4 s/epoch, 1.2 ms on CPU)
    row = next(line for line in md.splitlines() if line.startswith("| mlp_sieve | mse |"))
    assert "| 7.4 | 1.2 | 1.5 | 1.5 |" in row
    row = next(line for line in md.splitlines() if line.startswith("| mlp_sieve | diffusion_x"))
    assert "| 6.4 | 55.9 | 2.0 | 73.8 |" in row
    assert "CPU " in md and "torch threads" in md and "Untimed" in md

"""scripts/kde_diagnosis.py (docs/results.md: why Diffusion-KDE slows in the kitchen) reads a diffusion
checkpoint and a run's rollout states and reports the KDE's picks against plain samples at every width."""

import re
import runpy
import sys
from pathlib import Path

import numpy as np
import torch

from harness.registry import METHODS

REPO = Path(__file__).resolve().parents[2]


def test_the_diagnosis_reads_a_checkpoint_and_rollouts(tmp_path, monkeypatch, capsys):
    torch.manual_seed(0)
    cls = METHODS.get("diffusion_bc")
    m = cls(cls.Config(), (2, 30), 9, "mlp_sieve", seed=0)
    m.act_mean, m.act_std = torch.zeros(9), torch.full((9,), 0.5)
    m.obs_mean, m.obs_std = torch.zeros(30), torch.ones(30)
    m.save(tmp_path / "model.pt")
    rng = np.random.default_rng(0)
    np.savez(tmp_path / "rollouts.npz", states=rng.normal(size=(3, 11, 30)).astype(np.float32),
             actions=np.zeros((3, 10, 9), np.float32), seeds=np.arange(3))
    monkeypatch.setattr(sys, "argv", ["kde_diagnosis.py", str(tmp_path / "model.pt"),
                                      str(tmp_path / "rollouts.npz"), "--states", "6", "--samples", "8",
                                      "--widths", "0.1,0.4"])
    threads = torch.get_num_threads()
    try:
        runpy.run_path(str(REPO / "scripts" / "kde_diagnosis.py"), run_name="__main__")
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    assert out.startswith("6 states of 3 rollouts, 8 samples each")
    widths = re.findall(r"KDE width ([\d.]+): pick mean \|a\| ([\d.]+), distance to the samples' mean "
                        r"([\d.]+)", out)
    assert [w for w, *_ in widths] == ["0.1", "0.4"]
    plain = float(re.search(r"plain sample: mean \|a\| ([\d.]+)", out)[1])
    assert plain > 0 and all(float(a) > 0 for _, a, _ in widths)

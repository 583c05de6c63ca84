"""scripts/kde_diagnosis.py (docs/results.md: why Diffusion-KDE slows in the kitchen): at visited states, each
pick is the sample of highest Gaussian-KDE density in the model's scaled actions (scikit-learn's, computed
here), and the script prints what it measured."""

import re
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from sklearn.neighbors import KernelDensity

from harness.registry import METHODS

REPO = Path(__file__).resolve().parents[2]
SCRIPT = runpy.run_path(str(REPO / "scripts" / "kde_diagnosis.py"))


@pytest.fixture()
def model():
    torch.manual_seed(0)
    cls = METHODS.get("diffusion_bc")
    m = cls(cls.Config(), (2, 30), 9, "mlp_sieve", seed=0)
    # one action dimension 20x wider than the rest: a KDE in env units would pick by that dimension alone
    m.act_mean, m.act_std = torch.zeros(9), torch.tensor([10.0] + [0.5] * 8)
    m.obs_mean, m.obs_std = torch.zeros(30), torch.ones(30)
    return m


def test_each_pick_is_the_densest_sample_in_scaled_actions(model):
    states = np.random.default_rng(0).normal(size=(3, 11, 30)).astype(np.float32)
    d = SCRIPT["diagnose"](model, states, 6, 12, [0.1, 0.4])
    samples = d["samples"]
    assert samples.shape == (6, 12, 9) and d["plain"].shape == (6, 9)
    scaled = (samples - model.act_mean.numpy()) / model.act_std.numpy()
    for w, picks in d["picks"].items():
        for s in range(6):
            best = KernelDensity(bandwidth=w).fit(scaled[s]).score_samples(scaled[s]).argmax()
            np.testing.assert_allclose(picks[s], samples[s, best], rtol=1e-5, atol=1e-5)
    raw_best = [KernelDensity(bandwidth=0.4).fit(samples[s]).score_samples(samples[s]).argmax()
                for s in range(6)]
    scaled_best = [int(np.flatnonzero(np.isclose(samples[s], d["picks"][0.4][s], atol=1e-5).all(1))[0])
                   for s in range(6)]
    assert raw_best != scaled_best  # the scaling matters here, so the test tells the two apart


def test_the_script_prints_its_measurements(model, tmp_path, monkeypatch, capsys):
    model.save(tmp_path / "model.pt")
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
    assert float(re.search(r"plain sample: mean \|a\| ([\d.]+)", out)[1]) > 0

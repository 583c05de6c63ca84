import pytest

from harness.protocol import ProtocolError, expand
from harness.registry import SUITES


def test_grid_times_seeds():
    suite = SUITES.get("claw")
    jobs = expand(suite, "quick")
    n_cells = sum(len(g.archs) * len(g.samplers) for g in suite.grid)
    assert len(jobs) == n_cells * 3
    assert {j.seed for j in jobs} == {0, 1, 2}


def test_selection_by_method_arch_and_seeds():
    jobs = expand(SUITES.get("claw"), "quick", methods=["mse"], archs=["mlp_sieve"], seeds=2)
    assert [(j.method, j.arch, j.seed) for j in jobs] == [("mse", "mlp_sieve", 0), ("mse", "mlp_sieve", 1)]


def test_unknown_method_for_the_suite_names_the_valid_ones():
    with pytest.raises(ProtocolError, match=r"unknown method 'diffusion_bcc' for suite claw \(did you mean "
                                            r"'diffusion_bc'\?\); valid methods: mse, mean_var, "):
        expand(SUITES.get("claw"), "quick", methods=["diffusion_bcc"])


def test_unknown_arch_and_bad_seeds():
    with pytest.raises(ProtocolError, match="valid architectures: basic_mlp, mlp_sieve$"):
        expand(SUITES.get("claw"), "quick", archs=["resnet"])
    with pytest.raises(ProtocolError, match="at least 1"):
        expand(SUITES.get("claw"), "quick", seeds=-1)


def test_every_job_carries_its_resolved_config():
    job = expand(SUITES.get("claw"), "paper", methods=["diffusion_bc"])[0]
    cfg = job.resolved()
    assert cfg["method_config"] == {"n_timesteps": 50, "beta_min": 1e-4, "beta_max": 0.02, "variance": "posterior"}
    assert cfg["budget"]["batch_size"] == 32

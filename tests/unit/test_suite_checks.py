"""A typo in a suite fails at registration or expansion, in one line naming the valid choices."""

import dataclasses

import pytest

from harness.protocol import ProtocolError, expand
from harness.registry import METHODS, SUITES, Registry, RegistryError
from harness.specs import Budget, GridEntry, Suite

SMOKE = (Budget(name="smoke", epochs=1, batch_size=32, max_steps=2, n_eval=4, n_seeds=1),)


def suite(*grid: GridEntry, feeds=("claw_metrics",), encoder="auto", env="claw-v0") -> Suite:
    return Suite("typo", env, "a suite with a typo", grid, SMOKE, feeds=feeds, encoder=encoder)


def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value.args[0])
    assert "\n" not in msg
    return msg


def test_a_misspelt_architecture_fails_at_expansion():
    with pytest.raises(ProtocolError) as e:
        expand(suite(GridEntry.of("mse", ["mlp_seive"])), "smoke")
    msg = one_line(e)
    assert "unknown architecture 'mlp_seive'" in msg and "did you mean 'mlp_sieve'" in msg
    assert "valid architectures: basic_mlp, mlp_sieve, transformer" in msg and "method mse" in msg


def test_an_unknown_method_fails_at_expansion():
    with pytest.raises(ProtocolError) as e:
        expand(suite(GridEntry.of("diffusion_bcc", ["mlp_sieve"])), "smoke")
    msg = one_line(e)
    assert "suite typo" in msg and "did you mean 'diffusion_bc'" in msg and "valid methods:" in msg


def test_an_unknown_sampler_field_fails_at_expansion():
    with pytest.raises(ValueError) as e:
        expand(suite(GridEntry.of("diffusion_x", ["mlp_sieve"], samplers=[{"m": 8}])), "smoke")
    msg = one_line(e)
    assert "unknown field(s) m" in msg and "valid fields:" in msg and "M" in msg


def test_an_unknown_encoder_fails_at_expansion():
    with pytest.raises(ProtocolError, match="unknown encoder 'resnet19'.*did you mean 'resnet18'"):
        expand(suite(GridEntry.of("mse", ["mlp_sieve"]), encoder="resnet19"), "smoke")


def test_an_unknown_env_fails_at_expansion():
    with pytest.raises(ProtocolError, match="unknown env 'claw-v1'.*did you mean 'claw-v0'"):
        expand(suite(GridEntry.of("mse", ["mlp_sieve"]), env="claw-v1"), "smoke")


def test_an_unknown_feed_fails_when_the_suite_registers():
    bad = suite(GridEntry.of("mse", ["mlp_sieve"]), feeds=("claw_metrix",))
    with pytest.raises(RegistryError) as e:
        SUITES.add("typo", bad)
    msg = one_line(e)
    assert "unknown report 'claw_metrix'" in msg and "did you mean 'claw_metrics'" in msg
    assert "typo" not in SUITES.names()
    with pytest.raises(ProtocolError, match="unknown report 'claw_metrix'"):
        expand(bad, "smoke")  # an unregistered suite object is checked the same way


def test_a_method_lacking_the_contract_fails_when_it_registers():
    reg = Registry("method", "harness.test-none", "harness", check=METHODS.check)

    class NotAMethod:
        Config = dataclasses.make_dataclass("C", [])

    with pytest.raises(RegistryError, match="lacks Sampler, archs"):
        reg.add("broken", NotAMethod)


def test_an_env_must_subclass_the_env_contract():
    from harness.registry import ENVS

    with pytest.raises(RegistryError, match="not a subclass of harness.api.Env"):
        Registry("env", "harness.test-none", "harness", check=ENVS.check).add("plain", object)

from importlib.metadata import EntryPoint

import pytest

from harness import registry
from harness.registry import METHODS, Registry, RegistryError


def test_register_returns_the_class_and_get_finds_it():
    reg = Registry("thing", "harness.test-none", "harness")

    @reg.register("alpha")
    class Alpha:
        pass

    assert Alpha.__name__ == "Alpha"
    assert reg.get("alpha") is Alpha
    assert reg.names() == ["alpha"]


def test_duplicate_name_is_an_error():
    reg = Registry("thing", "harness.test-none", "harness")
    reg.add("alpha", object())
    with pytest.raises(RegistryError, match="duplicate thing name 'alpha'"):
        reg.add("alpha", object())


def test_unknown_name_lists_valid_names_and_closest_match():
    with pytest.raises(RegistryError) as e:
        METHODS.get("diffusion_bcc")
    msg = str(e.value)
    assert "did you mean 'diffusion_bc'" in msg
    assert "valid methods:" in msg and "mse" in msg


def test_names_with_double_underscore_are_refused():
    reg = Registry("thing", "harness.test-none", "harness")
    with pytest.raises(RegistryError):
        reg.register("a__b")


def test_entry_points_are_read_only_when_a_name_is_missing(monkeypatch, tmp_path):
    mod = tmp_path / "harness_test_plugin.py"
    mod.write_text("class Plugin:\n    '''a plug-in method'''\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    calls = []

    def fake_entry_points(group):
        calls.append(group)
        return [EntryPoint("plugged", "harness_test_plugin:Plugin", group)]

    monkeypatch.setattr(registry, "entry_points", fake_entry_points)
    reg = Registry("method", "harness.methods", "methods")
    reg.add("builtin", object())
    reg._builtins_loaded = True
    assert reg.get("builtin") is not None
    assert calls == []  # a built-in name needs no entry-point scan
    assert reg.get("plugged").__name__ == "Plugin"
    assert calls == ["harness.methods"]

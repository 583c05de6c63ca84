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


def _package(root, files):
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


FAKE_REGISTRIES = '''
from harness.registry import Registry, _check_suite
REPORTS = Registry("report", "harness.test-none", "{pkg}", module="report")
SUITES = Registry("suite", "harness.test-none", "{pkg}", module="suite", check=_check_suite)
'''


def test_a_report_module_may_import_its_suite_module(tmp_path, monkeypatch):
    """Registering the suite while its reports are still loading checks its feeds once they have all
    registered."""
    _package(tmp_path, {
        "fakereg_a.py": FAKE_REGISTRIES.format(pkg="fakeenvs_a"),
        "fakeenvs_a/__init__.py": "", "fakeenvs_a/alpha/__init__.py": "",
        "fakeenvs_a/alpha/report.py": ("from fakeenvs_a.alpha.suite import WEIGHTS\nfrom fakereg_a import "
                                       "REPORTS\n@REPORTS.register('alpha_table')\ndef "
                                       "alpha_table(ctx):\n    return []\n"),
        "fakeenvs_a/alpha/suite.py": ("from fakereg_a import SUITES\nfrom harness.specs import "
                                      "Budget, Suite\nWEIGHTS = (1.0,)\nSUITES.add('alpha', Suite('alpha', "
                                      "'claw-v0', 'd', (), (Budget(name='smoke'),), "
                                      "feeds=('alpha_table',)))\n"),
    })
    monkeypatch.syspath_prepend(str(tmp_path))
    import fakereg_a

    monkeypatch.setattr(registry, "REPORTS", fakereg_a.REPORTS)
    assert fakereg_a.REPORTS.get("alpha_table").__name__ == "alpha_table"
    assert fakereg_a.SUITES.get("alpha").feeds == ("alpha_table",)


def test_a_built_in_that_fails_to_import_says_why_at_every_lookup(tmp_path, monkeypatch):
    _package(tmp_path, {"fakeenvs_b/__init__.py": "", "fakeenvs_b/broken/__init__.py": "",
                        "fakeenvs_b/broken/report.py": "raise ImportError('boom: a missing dependency')\n"})
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("report", "harness.test-none", "fakeenvs_b", module="report")
    for _ in range(2):
        with pytest.raises(ImportError, match="boom"):
            reg.get("anything")

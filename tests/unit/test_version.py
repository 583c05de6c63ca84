"""The version has one source, ``harness.__version__``: the installed package's metadata and
``harness --version`` give it."""

import importlib.metadata

import pytest

import harness
from harness.cli import main


def test_harness_version_is_the_packages(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"harness (bc-harness) {harness.__version__}"
    assert importlib.metadata.version("bc-harness") == harness.__version__

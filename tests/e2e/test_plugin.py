"""The extending tutorial (docs/extending.md), run as written: a third-party package adds a method, a suite
using it and a table fed by that suite through entry points, with no change here. The package's files are
the page's titled code blocks and the commands its bash block."""

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TUTORIAL = ROOT / "docs" / "extending.md"
FENCE = re.compile(r'^```(\w+)(?: title="([^"]+)")?\n(.*?)^```$', re.MULTILINE | re.DOTALL)


def tutorial_blocks() -> tuple[dict[str, str], list[str]]:
    """The tutorial's files (title -> text) and the commands of its bash blocks, comments dropped."""
    files, commands = {}, []
    for lang, title, body in FENCE.findall(TUTORIAL.read_text()):
        if title:
            files[title] = body
        elif lang == "bash":
            commands += [line.split("#")[0].strip() for line in body.splitlines()
                         if line.split("#")[0].strip()]
    return files, commands


def test_the_tutorial_has_the_package_and_its_commands():
    files, commands = tutorial_blocks()
    assert ({"my_plugin/pyproject.toml", "my_plugin/my_plugin/method.py", "my_plugin/my_plugin/suite.py"}
            <= set(files))
    assert commands[0] == "pip install ./my_plugin" and all(c.startswith("harness ") for c in commands[1:])


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory):
    """The package written from the page and installed into a folder of its own (the test venv stays as it
    is), and the page's harness commands."""
    files, commands = tutorial_blocks()
    src = tmp_path_factory.mktemp("tutorial")
    for title, text in files.items():
        (src / title).parent.mkdir(parents=True, exist_ok=True)
        (src / title).write_text(text)
    site = tmp_path_factory.mktemp("plugin_site")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site)]
    if importlib.util.find_spec("setuptools"):
        cmd.append("--no-build-isolation")
    subprocess.run([*cmd, str(src / "my_plugin")], check=True, capture_output=True, timeout=300)
    return site, [shlex.split(c)[1:] for c in commands[1:]]


def harness(*args, cwd, site):
    env = {"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin", "HOME": str(cwd), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600, check=False)


def test_the_tutorial_runs_as_written(tutorial, workdir):
    site, commands = tutorial
    out = {}
    for args in commands:
        r = harness(*args, cwd=workdir, site=site)
        assert r.returncode == 0, f"harness {' '.join(args)}: {r.stderr[-2000:]}"
        out[args[0]] = r.stdout
    assert any(line.startswith("constant ") for line in out["list"].splitlines())
    assert "1 finished, 0 failed" in out["run"]
    md = (workdir / "reports" / "plugsuite" / "smoke" / "plug_table.md").read_text()
    assert "| constant |" in md and "Valid grabs" in md
    assert (workdir / "reports" / "plugsuite" / "smoke" / "claw_metrics.md").is_file()  # a built-in table too
    assert "Plug-in: valid grabs of the constant method" in (workdir / "reports" / "index.md").read_text()
    listed = harness("list", "reports", cwd=workdir, site=site)
    assert any(line.startswith("plug_table ") for line in listed.stdout.splitlines())


def test_without_the_plugin_the_name_is_unknown(workdir):
    r = harness("run", "--suite", "plugsuite", cwd=workdir, site=workdir)
    assert r.returncode == 2 and "unknown suite 'plugsuite'" in r.stderr

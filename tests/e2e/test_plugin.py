"""A third-party package adds a method, a suite using it and a table fed by that suite through entry
points, with no change here."""

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PLUGIN = '''
"""An out-of-tree method: the mean of the training actions, whatever the observation."""
from dataclasses import dataclass

from torch import nn

from harness.config import option
from harness.report import Context, Item, write_table
from harness.report.grid import cells, method_label, metric_cell
from harness.report.table import Column, Row, Table
from harness.specs import Budget, GridEntry, Suite
from methods.base import Method


@dataclass(frozen=True)
class ConstantConfig:
    """Options of the constant method."""

    scale: float = option(1.0, "multiplies the predicted action")


class Constant(Method):
    """Predicts one learnt action for every observation."""

    Config = ConstantConfig

    def build(self) -> nn.Module:
        return nn.Linear(1, self.action_dim)  # only its bias is used: the learnt constant action

    def loss(self, obs, actions, gen):
        return ((self.net.bias - actions) ** 2).mean()

    def sample_normalised(self, obs, n, gen, sampler):
        return (self.net.bias * self.config.scale).expand(len(obs), n, -1).clone()


def constant_table(ctx: Context) -> list[Item]:
    """The plug-in's own table: valid grabs per cell."""
    table = Table("plug_table", "Plug-in: valid grabs of the constant method", ("Method",),
                  (Column("valid_share", "Valid grabs", "higher"),))
    for key, rs in cells(ctx.runs).items():
        table.rows.append(Row((method_label(key),), {"valid_share": metric_cell(rs, "valid_share")}))
    return [write_table(ctx, table, ctx.runs)]


SUITE = Suite("plugsuite", "claw-v0", "the constant method on the claw game",
              (GridEntry.of("constant", ["mlp_sieve"]),),
              (Budget(name="smoke", epochs=1, batch_size=32, max_steps=3, max_train_examples=64, n_eval=8,
                      n_seeds=1),), feeds=("plug_table", "claw_metrics"))
'''

PYPROJECT = '''
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "harness-plugin-constant"
version = "0.0.1"

[project.entry-points."harness.methods"]
constant = "harness_plugin_constant:Constant"

[project.entry-points."harness.suites"]
plugsuite = "harness_plugin_constant:SUITE"

[project.entry-points."harness.reports"]
plug_table = "harness_plugin_constant:constant_table"

[tool.setuptools]
py-modules = ["harness_plugin_constant"]
'''


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory):
    src = tmp_path_factory.mktemp("plugin_src")
    (src / "harness_plugin_constant.py").write_text(textwrap.dedent(PLUGIN))
    (src / "pyproject.toml").write_text(PYPROJECT)
    site = tmp_path_factory.mktemp("plugin_site")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site)]
    if importlib.util.find_spec("setuptools"):
        cmd.append("--no-build-isolation")
    subprocess.run([*cmd, str(src)], check=True, capture_output=True, timeout=300)
    return site


def harness(*args, cwd, site):
    env = {"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin", "HOME": str(cwd), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600, check=False)


def test_an_installed_plugin_method_is_listed_and_runs_by_name(plugin_site, workdir):
    listed = harness("list", "methods", cwd=workdir, site=plugin_site)
    assert listed.returncode == 0, listed.stderr
    assert any(line.startswith("constant ") for line in listed.stdout.splitlines())
    run = harness("run", "--suite", "plugsuite", "--budget", "smoke", "--workers", "1", cwd=workdir,
                  site=plugin_site)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "1 finished, 0 failed" in run.stdout
    listed = harness("list", "reports", cwd=workdir, site=plugin_site)
    assert any(line.startswith("plug_table ") for line in listed.stdout.splitlines())
    rep = harness("report", cwd=workdir, site=plugin_site)
    assert rep.returncode == 0, rep.stderr[-2000:]
    md = (workdir / "reports" / "plugsuite" / "smoke" / "plug_table.md").read_text()
    assert "| constant |" in md and "Valid grabs" in md
    assert (workdir / "reports" / "plugsuite" / "smoke" / "claw_metrics.md").is_file()  # a built-in table too
    assert "Plug-in: valid grabs of the constant method" in (workdir / "reports" / "index.md").read_text()


def test_without_the_plugin_the_name_is_unknown(workdir):
    r = harness("run", "--suite", "plugsuite", cwd=workdir, site=workdir)
    assert r.returncode == 2 and "unknown suite 'plugsuite'" in r.stderr

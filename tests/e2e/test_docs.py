"""The documentation site (mkdocs.yml, docs/) builds offline with warnings as errors: a broken link or anchor
fails the build, and the built pages load nothing from the network."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def build(root: Path, out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f",
                           str(root / "mkdocs.yml"), "-d", str(out)], capture_output=True, text=True, env=env,
                          timeout=300, check=False)


def test_the_site_builds_strict_with_every_page_and_the_leaderboard(tmp_path):
    r = build(ROOT, tmp_path / "site")
    assert r.returncode == 0, r.stderr[-3000:]
    site = tmp_path / "site"
    for page in ("index.html", "getting-started.html", "extending.html", "suites/kitchen.html",
                 "leaderboard/index.html", "leaderboard/kitchen/paper/kitchen_main.html"):
        assert (site / page).is_file(), page
    external = re.compile(r'<(?:link|script)[^>]*(?:href|src)="(?:https?:)?//')
    for page in site.rglob("*.html"):
        assert not external.search(page.read_text()), f"{page} loads a resource from the network"


def test_a_broken_link_fails_the_build(tmp_path):
    copy = tmp_path / "repo"
    copy.mkdir()
    shutil.copy(ROOT / "mkdocs.yml", copy / "mkdocs.yml")
    shutil.copytree(ROOT / "docs", copy / "docs",
                    ignore=shutil.ignore_patterns("*.pdf", "*.parquet", "*.png"))
    page = copy / "docs" / "faults.md"
    page.write_text(page.read_text() + "\nSee [the methods](methods.md#no-such-anchor).\n")
    r = build(copy, tmp_path / "site")
    assert r.returncode != 0 and "no-such-anchor" in r.stderr


def test_every_environment_variable_the_code_reads_is_documented():
    """``git grep HARNESS_`` outside the tests and docs: only the settings the getting-started page lists."""
    used = set()
    for root in ("harness", "methods", "envs"):
        for path in (ROOT / root).rglob("*.py"):
            used |= set(re.findall(r"\bHARNESS_[A-Z0-9_]+\b", path.read_text()))
    table = (ROOT / "docs" / "getting-started.md").read_text()
    documented = set(re.findall(r"^\| `(HARNESS_[A-Z0-9_]+)` \|", table, re.MULTILINE))
    assert used and used <= documented, sorted(used - documented)

"""The committed leaderboard page (docs/leaderboard) rebuilds from the committed export (results/reference)
alone, byte for byte, as a new user's fresh clone would rebuild it: no demonstrations, no tracking store, an
empty output directory. What the tables read from the datasets comes from the export; no file carries a date
or a path of the machine that built it."""

import os
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from tests.unit.test_constraints import pins

REPO = Path(__file__).resolve().parents[2]
PAGE = REPO / "docs" / "leaderboard"
EXPORT = REPO / "results" / "reference"
#: the libraries whose versions reach the page's bytes (the figures' PNG and PDF, runs.parquet, the intervals'
#: bootstrap draws); constraints.txt pins them, with everything else, for `make`
PAGE_STACK = ("matplotlib", "pillow", "fonttools", "numpy", "pandas", "pyarrow", "scipy", "mlflow")


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.slow
@pytest.mark.ci
def test_the_reference_page_rebuilds_from_the_export_byte_for_byte(tmp_path):
    # the page was built with constraints.txt's libraries: another version fails below for that reason alone
    want_versions = pins()

    def installed(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    other = {name: (installed(name), want_versions.get(name)) for name in PAGE_STACK
             if installed(name) != want_versions.get(name)}
    assert not other, (f"installed (constraints.txt): {other}; install the pinned ones with `.venv/bin/pip "
                       "install -c constraints.txt -e '.[test]'`, or after a deliberate upgrade run `make "
                       "constraints` and rebuild the page")
    # a clean environment: no data directory of the session, no tracking URI, no test settings of the envs
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HARNESS_", "MLFLOW_"))}
    env["HARNESS_DATA_DIR"] = str(tmp_path / "no-data")
    out = tmp_path / "page"
    run = subprocess.run([sys.executable, "-m", "harness", "report", "--from", "results/reference", "--out",
                          str(out)],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=1200, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    assert not (tmp_path / "no-data").exists()  # nothing was built
    want, got = _files(PAGE), _files(out)
    assert sorted(got) == sorted(want)
    assert [name for name in want if want[name] != got[name]] == [], ("rebuild with `harness report --from "
        "results/reference --out docs/leaderboard` (docs/results.md) after a change to the reports or the "
        "export")

    carried = {p.read_bytes() for p in (EXPORT / "datasets").rglob("*") if p.is_file()}
    for name, data in got.items():
        if name.endswith(".pdf") and data not in carried:  # a file carried over verbatim keeps its bytes
            assert b"/CreationDate" not in data and b"Matplotlib v" not in data, name
        if name.endswith(".png") and data not in carried:
            assert b"tEXtSoftware" not in data, name
        if name.endswith((".html", ".md", ".tex")):
            text = data.decode()
            assert not re.search(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d", text), name  # no time of the build
            for path in (str(REPO), str(tmp_path), "/tmp/", "/home/", "/root/", "/Users/"):
                assert path not in text, (name, path)

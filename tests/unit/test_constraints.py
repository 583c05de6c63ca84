"""constraints.txt pins every library the project and its tests depend on, at a version the project's own
ranges admit: `make` installs with it, so a fresh clone (CI) gets the libraries the committed page was built
with, and a dependency added to pyproject.toml without a pin fails here rather than floating in CI."""

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

tomllib = pytest.importorskip("tomllib", reason="Python 3.11+ (constraints.txt pins 3.11's builds)")

REPO = Path(__file__).resolve().parents[2]


def pins() -> dict[str, str]:
    """constraints.txt as {normalised name: version}; each line must be name==version, each name once."""
    out = {}
    for n, line in enumerate((REPO / "constraints.txt").read_text().splitlines(), 1):
        line = line.split("#")[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s=]+)", line)
        assert m, f"constraints.txt:{n}: not name==version: {line!r}"
        name = canonicalize_name(m[1])
        assert name not in out, f"constraints.txt:{n}: {m[1]} pinned twice"
        out[name] = m[2]
    return out


def test_every_dependency_is_pinned_within_its_range():
    # every extra's, the `ray` extra's too (a cluster's install; scripts/constraints.sh adds what it pulls in)
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extra = [r for group in project["optional-dependencies"].values() for r in group]
    reqs = [Requirement(r) for r in (*project["dependencies"], *extra)]
    pinned = pins()
    pin = {r: pinned.get(canonicalize_name(r.name)) for r in reqs}  # each requirement's pin, None if none
    unpinned = [r.name for r, version in pin.items() if version is None]
    assert unpinned == [], f"not in constraints.txt: {unpinned} (make constraints writes it from .venv)"
    outside = {r.name: (version, str(r.specifier)) for r, version in pin.items()
               if not r.specifier.contains(version, prereleases=True)}
    assert outside == {}, f"pinned outside pyproject.toml's range: {outside}"


def test_torch_is_pinned_as_the_makefile_installs_it():
    # the CPU wheel on disk is torch==2.13.0; a constraint with a local label (+cpu) would not match it
    make = (REPO / "Makefile").read_text()
    version = re.search(r"pip install -q -c \$\(CONSTRAINTS\) torch==(\S+)", make)[1]
    assert pins()["torch"] == version
    # every install but pip's own upgrade applies the constraints
    installs = re.findall(r"^\t\$\(BIN\)/python -m pip install .*$", make, flags=re.MULTILINE)
    assert len(installs) == 4
    assert all("-c $(CONSTRAINTS)" in line for line in installs if "--upgrade pip" not in line)

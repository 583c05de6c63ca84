#!/usr/bin/env bash
# Print constraints.txt for the environment of the given Python (default .venv/bin/python): every installed
# distribution at its version, but the project itself; torch without its local label (+cpu), which the
# Makefile installs first as torch==2.13.0. Then the libraries that the `ray` extra (Ray's dashboard, for a
# cluster: docs/cluster.md) adds and .venv does not hold, as pip resolves that extra against those pins (a
# dry run: it installs nothing, but needs the package index).
set -euo pipefail
python=${1:-.venv/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$python" -m pip freeze --exclude-editable --disable-pip-version-check | grep -v -E '^(#|-e )' \
  | sed -E 's/\+cpu$//' > "$tmp/venv.txt"
mapfile -t extra < <("$python" -c 'import tomllib
for r in tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["ray"]: print(r)')
"$python" -m pip install --dry-run --ignore-installed --quiet --disable-pip-version-check \
  --report "$tmp/ray.json" -c "$tmp/venv.txt" "${extra[@]}" > /dev/null
"$python" - "$tmp/venv.txt" "$tmp/ray.json" > "$tmp/extra.txt" <<'PY'
import json, sys
from packaging.utils import canonicalize_name
have = {canonicalize_name(line.split("==")[0]) for line in open(sys.argv[1]) if "==" in line}
for item in json.load(open(sys.argv[2]))["install"]:
    meta = item["metadata"]
    if canonicalize_name(meta["name"]) not in have:
        print(f"{meta['name']}=={meta['version']}")
PY
cat <<'HEAD'
# The versions the tests, the committed leaderboard page (docs/leaderboard) and the reference export were
# made with: `make` installs with these constraints (pip install -c), so a fresh clone, CI included, gets the
# same libraries, and the page rebuilds byte for byte (its PNG, PDF and Parquet bytes depend on matplotlib,
# Pillow, fontTools, NumPy, pandas and pyarrow). Written by `make constraints` (scripts/constraints.sh) after
# an upgrade, before the page is rebuilt. For CPython 3.11 on x86-64 Linux; torch is installed first, as
# torch==2.13.0 (the CPU wheel). It also pins what the `ray` extra adds for a cluster (Ray's dashboard:
# `pip install -c constraints.txt -e '.[ray]'`), which `make` does not install.
HEAD
cat "$tmp/venv.txt" "$tmp/extra.txt" | LC_ALL=C sort -f

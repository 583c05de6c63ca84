#!/usr/bin/env bash
# Print constraints.txt for the environment of the given Python (default .venv/bin/python): every installed
# distribution at its version, but the project itself; torch without its local label (+cpu), which the
# Makefile installs first as torch==2.13.0.
set -euo pipefail
python=${1:-.venv/bin/python}
cat <<'HEAD'
# The versions the tests, the committed leaderboard page (docs/leaderboard) and the reference export were
# made with: `make` installs with these constraints (pip install -c), so a fresh clone, CI included, gets the
# same libraries, and the page rebuilds byte for byte (its PNG, PDF and Parquet bytes depend on matplotlib,
# Pillow, fontTools, NumPy, pandas and pyarrow). Written by `make constraints` (scripts/constraints.sh) after
# an upgrade, before the page is rebuilt. For CPython 3.11 on x86-64 Linux; torch is installed first, as
# torch==2.13.0 (the CPU wheel).
HEAD
"$python" -m pip freeze --exclude-editable --disable-pip-version-check | grep -v -E '^(#|-e )' \
  | sed -E 's/\+cpu$//' | LC_ALL=C sort -f

# The two commands of the README. Both create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
# every library at the version the tests and the committed leaderboard page were made with (see its header)
CONSTRAINTS := constraints.txt

.PHONY: run test lint bench docs clean browser constraints

$(STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(BIN)/python || $(PY) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else \
	  f"$(PY) is Python {sys.version.split()[0]}: constraints.txt pins the builds of Python 3.11 (make PY=python3.11)")'
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The CPU wheel of torch 2.13.0; an unpinned torch pulls a multi-GB CUDA build.
	$(BIN)/python -m pip install -q -c $(CONSTRAINTS) torch==2.13.0
	$(BIN)/python -m pip install -q -c $(CONSTRAINTS) -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -c $(CONSTRAINTS) -e '.[test]'
	touch $(TEST_STAMP)

# after upgrading a library in .venv on purpose: write its versions to constraints.txt, then rebuild the page
# (harness report --from results/reference --out docs/leaderboard) and commit both
constraints: | $(TEST_STAMP)
	bash scripts/constraints.sh $(BIN)/python > $(CONSTRAINTS).new && mv $(CONSTRAINTS).new $(CONSTRAINTS)

run: $(STAMP)
	$(BIN)/harness run --suite claw --budget quick
	$(BIN)/harness report
	@echo "Report: $(CURDIR)/reports/index.md"

# The leaderboard page's browser test needs Debian's headless Chromium and its driver (browser builds that
# download themselves cannot be fetched here); installed when missing, where apt-get may run.
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	  ( $$(command -v sudo) apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive $$(command -v sudo) apt-get install -y -qq chromium chromium-driver ) || \
	  echo "could not install chromium chromium-driver: the browser test will say how"

# the default suite, then the slow tests CI must run too (marked ci: the kitchen and aim smoke grids, Ray, the
# tracking server, the fault injections)
test: $(TEST_STAMP) browser lint
	$(BIN)/python -m pytest -q
	$(BIN)/python -m pytest -q -m ci

# ruff with the configured rules and line length (pyproject.toml)
lint: $(TEST_STAMP)
	$(BIN)/ruff check .

# the documentation site (mkdocs.yml, docs/) into site/, warnings (a broken link or anchor) as errors
docs: $(TEST_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict
	@echo "Site: $(CURDIR)/site/index.html"

bench: $(TEST_STAMP)
	$(BIN)/python -m pytest -q benchmarks -m '' --benchmark-only

clean:
	rm -rf $(VENV) results reports site

# Every target sets itself up: it creates .venv if missing and installs the package into it,
# at the versions of the lock file (LOCK=, empty, installs the newest the ranges allow).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LOCK ?= requirements/py311.lock
# The stamp names the lock it installed (newest: LOCK empty), so that switching back to
# the lock reinstalls the locked versions; an install removes the other stamps.
STAMP := $(VENV)/.installed-$(if $(LOCK),$(notdir $(LOCK)),newest)
PIP_VERSION := 26.3.1

.PHONY: demo test test-slow test-all bench docs-check lint lock lock-name clean

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet "pip==$(PIP_VERSION)"
	$(BIN)/python -m pip install --quiet $(if $(LOCK),-c $(LOCK)) -e ".[test]"
	rm -f $(VENV)/.installed $(VENV)/.installed-*
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/rodservo demo --out out/demo

# The suite in two steps, nothing dropped: `make test` the unit and component tests (about
# 2.5 min here), `make test-slow` the tests marked slow (closed loops, whole scenes, the
# command line end to end: about 5.5 min); CI (.ci/run) runs both. `make test-all`: both.
test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

# The docs' expensive commands (sweeps, explore, an atlas), as written, in a fresh folder
# (tests/doc_commands.py; the cheap ones run in the tests): about an hour here.
docs-check: $(STAMP)
	$(BIN)/python tests/doc_commands.py

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

# Refresh the lock: the newest versions pyproject.toml's ranges admit on Python 3.11 (uv
# resolves; pip installs). Run the tests after it, and commit the lock only if they pass.
lock-name:
	@test -n "$(LOCK)" || { echo "make lock: LOCK is empty: name the file to write (make lock LOCK=requirements/py311.lock)" >&2; exit 2; }

lock: lock-name $(STAMP)
	$(BIN)/python -m pip install --quiet uv
	$(BIN)/uv pip compile pyproject.toml --extra test --upgrade --python-version 3.11 \
		--python-platform x86_64-manylinux_2_34 --custom-compile-command "make lock" \
		-o $(LOCK)

clean:
	rm -rf out .pytest_cache

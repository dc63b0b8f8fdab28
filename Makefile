# graff: the two commands of the README, each doing all set-up on a fresh machine.
#   make quickstart   run the main job on the built-in objects
#   make test         run the test suite
VENV   ?= .venv
PYTHON ?= python3
export MUJOCO_GL ?= egl

STAMP := $(VENV)/.installed

.PHONY: setup quickstart test test-slow bench lint

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --no-cache-dir --upgrade pip
	$(VENV)/bin/pip install --quiet --no-cache-dir -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

quickstart: $(STAMP)
	$(VENV)/bin/graff quickstart

test: $(STAMP)
	$(VENV)/bin/pytest -q

test-slow: $(STAMP)
	$(VENV)/bin/pytest -q -m slow

bench: $(STAMP)
	$(VENV)/bin/graff bench --out results/bench.json

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy src/graff

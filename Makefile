# Two commands do everything on a fresh clone (see README):
#   make run    make setup, then run the main job: python scripts/run_stack.py $(ARGS)
#   make test   make setup, then run ruff, mypy and the whole test suite
# make setup alone creates .venv and installs the package with its dev extra (pip install -e '.[dev]'); it is
# idempotent: the venv is (re)built only when pyproject.toml changes.

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ARGS ?=
PYTEST_WORKERS ?= 2

.PHONY: setup run test tests lint unit slow clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

run: setup
	$(PY) scripts/run_stack.py $(ARGS)

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check pher_msgs_py pher_sim_node pher_learner_node scripts tests examples
	$(PY) -m mypy

# The whole suite runs in one pytest-xdist session on $(PYTEST_WORKERS) workers: the slow (learning, end-to-end)
# tests are collected first (tests/conftest.py), so xdist deals them out across the workers at the start and the
# ~1,200 short tests fill the workers around them; none of the long ones is left to run alone at the end.
# `make unit` and `make slow` run either part alone. No test asserts a wall-clock budget: the learning tests
# count env steps, and every wait is for an event, with a timeout.
tests: setup
	$(PY) -m pytest -n $(PYTEST_WORKERS) --timeout 900 --durations 30

unit: setup
	$(PY) -m pytest -m "not slow" -n $(PYTEST_WORKERS) --timeout 600 --durations 25

slow: setup
	$(PY) -m pytest -m slow -n $(PYTEST_WORKERS) --timeout 900 --durations 0; rc=$$?; [ $$rc -eq 5 ] && rc=0; exit $$rc

test: lint tests

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis

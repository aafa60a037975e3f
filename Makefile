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

.PHONY: setup run test lint unit slow clean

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

# Fast tests in parallel, then the learning / end-to-end tests one at a time: they are CPU-bound, so on a 2-core
# AVX2-only AMD EPYC two at once take as long in all (6:05 against 6:02) and double each one's time.
# No test asserts a wall-clock budget.
unit: setup
	$(PY) -m pytest -m "not slow" -n $(PYTEST_WORKERS) --timeout 600 --durations 25

slow: setup
	$(PY) -m pytest -m slow --timeout 900 --durations 0; rc=$$?; [ $$rc -eq 5 ] && rc=0; exit $$rc

test: lint unit slow

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis

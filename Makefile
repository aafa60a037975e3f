# Two commands do everything on a fresh clone (see README):
#   make run    set up .venv (once) and run the main job: python scripts/run_stack.py
#   make test   set up .venv (once) and run ruff, mypy and the whole test suite
# Both are idempotent: the venv is (re)built only when pyproject.toml changes.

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
	$(PY) -m ruff format --check pher_msgs_py pher_sim_node pher_learner_node scripts tests
	$(PY) -m mypy

# Fast tests in parallel, then the learning / end-to-end tests one at a time: they are CPU-bound, so two at once
# took as long in all (6:05 against 6:02 here) and doubled each one's time. No test asserts a wall-clock budget.
unit: setup
	$(PY) -m pytest -m "not slow" -n $(PYTEST_WORKERS) --timeout 600 --durations 25

slow: setup
	$(PY) -m pytest -m slow --timeout 900 --durations 0; rc=$$?; [ $$rc -eq 5 ] && rc=0; exit $$rc

test: lint unit slow

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis

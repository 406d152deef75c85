# blindkit developer commands. Each target makes its own virtual environment in .venv,
# installing through constraints/cpu.txt (a CPU torch that lies on this machine's disk).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: quickstart test lint bench clean

$(STAMP): pyproject.toml constraints/cpu.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints/cpu.txt -e '.[dev]'
	touch $(STAMP)

## The main job: generate data, train a car-blind encoder, evaluate, write runs/quickstart/report.md
quickstart: $(STAMP)
	$(VENV)/bin/blindkit experiment quickstart --out runs/quickstart

## Lint, type-check and run the test suite (what CI runs)
test: $(STAMP)
	$(VENV)/bin/ruff check src tests plugins tools
	$(VENV)/bin/mypy
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests plugins tools
	$(VENV)/bin/ruff format --check src tests plugins tools
	$(VENV)/bin/mypy

## Benchmarks: each prints one JSON line
bench: $(STAMP)
	for f in tests/benchmarks/*.py; do $(PY) $$f; done

clean:
	rm -rf $(VENV) build dist .pytest_cache .mypy_cache .ruff_cache

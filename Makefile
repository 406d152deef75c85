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

## Benchmarks: each prints one JSON line. Their own environment: vector-quantize-pytorch is a
## comparison, not a dependency.
BENCH := .venv-bench
bench:
	test -x $(BENCH)/bin/python || $(PYTHON) -m venv $(BENCH)
	$(BENCH)/bin/python -m pip install -q -c constraints/cpu.txt -e . vector-quantize-pytorch
	for f in tests/benchmarks/*.py; do $(BENCH)/bin/python $$f || exit 1; done

clean:
	rm -rf $(VENV) $(BENCH) build dist .pytest_cache .mypy_cache .ruff_cache

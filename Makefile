# Quick start: `make demo`, then `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench check clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/harness run scenarios/default.yaml --out runs/default
	@echo "plots: runs/default/plots/"

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 tests

check: $(STAMP)
	$(BIN)/harness check scenarios --duration 120

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_spine.py
	$(BIN)/python benchmarks/bench_imu.py
	$(BIN)/python benchmarks/bench_filter.py
	$(BIN)/python benchmarks/bench_mavlink.py

clean:
	rm -rf runs .pytest_cache

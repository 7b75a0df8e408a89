# Quick start: `make demo`, then `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench check paper clean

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

PAPER := standalone-mems gnss-mems-uncompensated gnss-mems-compensated outage-mems outage-tactical
paper: $(STAMP)
	@for s in $(PAPER); do $(BIN)/harness run scenarios/paper/$$s.yaml --quiet --out runs/paper/$$s || exit 1; done
	@for m in simplified9 psi9 psi15; do $(BIN)/harness run scenarios/paper/models-mems.yaml --quiet \
	  --set filter.model=$$m --out runs/paper/models-mems-$$m || exit 1; done
	$(BIN)/harness report $(addprefix runs/paper/,$(PAPER)) runs/paper/models-mems-simplified9 \
	  runs/paper/models-mems-psi9 runs/paper/models-mems-psi15 --out runs/paper

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_spine.py
	$(BIN)/python benchmarks/bench_imu.py
	$(BIN)/python benchmarks/bench_filter.py
	$(BIN)/python benchmarks/bench_mavlink.py
	$(BIN)/python benchmarks/bench_montecarlo.py

clean:
	rm -rf runs .pytest_cache

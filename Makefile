# Quick start: `make demo`, then `make test`. Both create .venv when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-slow test-report interop bench check paper readme docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	# the distribution was called harness before flightnav-harness: an older .venv's copy goes
	-@$(BIN)/python -m pip uninstall --quiet --yes harness >/dev/null 2>&1
	$(BIN)/python -m pip install --quiet -e '.[test,docs]'
	# EGM96 for MSL altitudes (PyPI has no geoid grid; Debian's proj-data does): where apt is there
	@if [ -f /usr/share/proj/egm96_15.gtx ]; then :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get install -y -q proj-data >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q proj-data >/dev/null 2>&1) || echo "make: proj-data not installed: MSL altitudes will be ellipsoidal (a warning says so)"; \
	  else sudo -n apt-get install -y -q proj-data >/dev/null 2>&1 || echo "make: proj-data not installed (needs root): MSL altitudes will be ellipsoidal (a warning says so)"; fi; \
	else echo "make: no apt: install PROJ's egm96_15.gtx into PROJ_DATA for MSL altitudes"; fi
	# MAVProxy for the client tests, without its GUI and map dependencies (vtk, opencv, wx); its test
	# fails, not skips, where it is missing
	$(BIN)/python -m pip install --quiet --no-deps MAVProxy==1.8.75 pynmeagps pyserial defusedxml
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/harness run scenarios/default.yaml --out runs/default
	@echo "plots: runs/default/plots/"
	@echo "harness is in .venv/bin: '. .venv/bin/activate' puts it on the PATH for the README's commands"

# both tiers in one session: the longest tests are handed out first, one at a time as a worker frees
# up (--maxschedchunk 1; tests/conftest.py orders them), and the short ones fill the end, so neither
# worker waits long for the other
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --maxschedchunk 1 tests

# the fast tier alone (under 5 minutes on a quiet 2-core machine), and the long statistical one
test-fast: $(STAMP)
	$(BIN)/python -m pytest -n 2 --maxschedchunk 1 -m "not slow" tests

test-slow: $(STAMP)
	$(BIN)/python -m pytest -n 2 --maxschedchunk 1 -m slow tests

# the whole suite once, then the 20 slowest tests and every skip with its reason (runs/test-report.txt);
# it records every test's duration in tests/durations.json, which orders the tests of later runs
test-report: $(STAMP)
	@mkdir -p runs
	HARNESS_RECORD_DURATIONS=1 $(BIN)/python -m pytest -n 2 --maxschedchunk 1 --durations=20 tests > runs/test-report.txt 2>&1; s=$$?; \
	sed -n '/slowest 20 durations/,$$p' runs/test-report.txt; exit $$s

# the third-party client tests alone (MAVSDK, MAVProxy); make test runs them too
interop: $(STAMP)
	$(BIN)/python -m pytest -n 2 --maxschedchunk 1 tests/test_clients.py

check: $(STAMP)
	$(BIN)/harness check scenarios --jobs 2

PAPER := standalone-mems gnss-mems-uncompensated gnss-mems-compensated outage-mems outage-tactical
paper: $(STAMP)
	@for s in $(PAPER); do $(BIN)/harness run scenarios/paper/$$s.yaml --quiet --out runs/paper/$$s || exit 1; done
	@for m in simplified9 psi9 psi15; do $(BIN)/harness run scenarios/paper/models-mems.yaml --quiet \
	  --set filter.model=$$m --out runs/paper/models-mems-$$m || exit 1; done
	$(BIN)/harness report $(addprefix runs/paper/,$(PAPER)) runs/paper/models-mems-simplified9 \
	  runs/paper/models-mems-psi9 runs/paper/models-mems-psi15 --out runs/paper

# rewrite the README's generated result tables from real runs of the shipped scenarios
readme: $(STAMP)
	$(BIN)/python -m harness.readme

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_whole.py
	$(BIN)/python benchmarks/bench_spine.py
	$(BIN)/python benchmarks/bench_imu.py
	$(BIN)/python benchmarks/bench_filter.py
	$(BIN)/python benchmarks/bench_mavlink.py
	$(BIN)/python benchmarks/bench_montecarlo.py
	$(BIN)/python benchmarks/bench_memory.py

# the manual, as the suite builds it (tests/test_docs.py): site/index.html
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet
	@echo "the manual: site/index.html"

clean:
	rm -rf runs site .pytest_cache

# Quick start: `make run` (set up, run the main job), `make test` (set up, run the test suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/paper

.PHONY: setup run simulate test bench bench-deps clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -qq --upgrade pip
	$(BIN)/pip install -qq -e ".[test,live]"
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/wmr-hil bench --out $(OUT)
	$(BIN)/wmr-hil plot $(OUT)/run.mcap --out $(OUT)/figures

simulate: $(STAMP)
	$(BIN)/wmr-hil simulate --plots $(OUT)/simulate --json $(OUT)/simulate/metrics.json

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2   # two workers: many tests wait on processes, not the CPU

bench-deps:
	command -v cyclictest >/dev/null || (apt-get update -q && apt-get install -y -q rt-tests)

bench: $(STAMP) bench-deps
	$(BIN)/python benchmarks/controller_benchmarks.py
	$(BIN)/python benchmarks/bus_benchmarks.py
	$(BIN)/python benchmarks/plant_benchmarks.py
	$(BIN)/python benchmarks/firmware_benchmarks.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache

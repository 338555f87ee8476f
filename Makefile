# Quick start: `make run` (set up, run the main job), `make test` (set up, run the test suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/paper
PACKAGES := bus controller firmware_sim host_realtime plant_emulator runlog tools wmr_hil_errors

# the benchmarks of benchmarks/ that `make benchmarks` runs (NAME_benchmarks.py each; mutation takes
# hours: add it by hand), where their JSON reports go, and the page they are written into
BENCHMARKS ?= controller bus plant firmware realtime runlog mavlink live campaign repeat casecpu judge analyze
BENCH_OUT ?= out/benchmarks
BENCH_PAGE ?= docs/benchmarks.md

.PHONY: setup bytecode run simulate test test-stress stress-deps bench benchmarks bench-deps profile-deps clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -qq --upgrade pip
	$(BIN)/pip install -qq -e ".[test,live]"
	touch $(STAMP)

setup: $(STAMP) bytecode

# the project's bytecode, written even where PYTHONDONTWRITEBYTECODE is set (as on this workplace):
# every plant and firmware start would compile ~50 modules from source again (50-70 ms each, far
# more in the VM of the vcan tests); a source edited later is still recompiled when imported
bytecode: $(STAMP)
	@$(BIN)/python -m compileall -q -j 0 $(PACKAGES)

run: $(STAMP) bytecode
	$(BIN)/wmr-hil bench --out $(OUT)
	$(BIN)/wmr-hil plot $(OUT)/run.mcap --out $(OUT)/figures

simulate: $(STAMP)
	$(BIN)/wmr-hil simulate --plots $(OUT)/simulate --json $(OUT)/simulate/metrics.json

test: $(STAMP) bytecode
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup   # two workers: many tests wait on processes, not the CPU

# the suite N times (make test-stress N=3) with a CPU hog on every CPU (stress-ng, one worker per
# CPU), each run's results in out/stress/run-I.xml; then the failures per test over all runs
# (tests/stress_report.py). The hog is killed at the end, also when a run fails or on ^C.
N ?= 5
STRESS_OUT ?= out/stress

stress-deps:
	command -v stress-ng >/dev/null || (apt-get update -q && apt-get install -y -q stress-ng)

test-stress: $(STAMP) bytecode stress-deps
	@rm -rf $(STRESS_OUT) && mkdir -p $(STRESS_OUT)
	@stress-ng --cpu 0 --quiet & hog=$$!; \
	trap 'kill $$hog 2>/dev/null; wait $$hog 2>/dev/null' EXIT INT TERM; \
	for i in $$(seq $(N)); do \
		echo "test-stress: run $$i of $(N) (CPU hog: stress-ng pid $$hog)"; \
		$(BIN)/python -m pytest -q -n 2 --dist loadgroup -p no:cacheprovider \
			--junitxml=$(STRESS_OUT)/run-$$i.xml >$(STRESS_OUT)/run-$$i.log 2>&1; \
		tail -n 1 $(STRESS_OUT)/run-$$i.log; \
	done; \
	$(BIN)/python tests/stress_report.py $(STRESS_OUT)/run-*.xml

bench-deps:
	command -v cyclictest >/dev/null || (apt-get update -q && apt-get install -y -q rt-tests)

# casecpu's split by bucket samples the processes with py-spy (the [profile] extra)
profile-deps: $(STAMP)
	@$(BIN)/python -c "import shutil, sys; sys.exit(not shutil.which('py-spy', path='$(BIN)'))" \
		|| $(BIN)/pip install -qq -e ".[profile]"

# every benchmark prints its JSON report; benchmarks/write_page.py writes docs/benchmarks.md from
# them (machine and date at the top; a benchmark not run keeps its earlier figures)
benchmarks: $(STAMP) bytecode $(if $(filter firmware realtime,$(BENCHMARKS)),bench-deps) \
		$(if $(filter casecpu,$(BENCHMARKS)),profile-deps)
	@mkdir -p $(BENCH_OUT)
	@for b in $(BENCHMARKS); do \
	  echo "benchmark $$b → $(BENCH_OUT)/$$b.json"; \
	  PYTHONPATH=$(CURDIR):$(CURDIR)/benchmarks $(BIN)/python benchmarks/$${b}_benchmarks.py \
	    --json $(BENCH_OUT)/$$b.json > $(BENCH_OUT)/$$b.log || { tail -20 $(BENCH_OUT)/$$b.log; exit 1; }; \
	done
	$(BIN)/python benchmarks/write_page.py $(foreach b,$(BENCHMARKS),$(BENCH_OUT)/$(b).json) --out $(BENCH_PAGE) --update-carried \
	  --command 'make benchmarks$(if $(filter command line,$(origin BENCHMARKS)), BENCHMARKS="$(BENCHMARKS)")'

# the four quick ones (as before `make benchmarks` existed)
bench:
	$(MAKE) benchmarks BENCHMARKS="controller bus plant firmware"

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache

# Quick start: `make demo` (main job) and `make test` (tests and lint). Both bootstrap .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo flight-demo test lint bench maps clean

$(STAMP): pyproject.toml
	@$(PY) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11+ is needed (set PY=python3.11)")'
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[sim,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl-harness run --scenario scenarios/scenario_one.toml --uavs 3 --target P1 --strategy informed --reward B --seed 2 --out logs/demo

flight-demo: $(STAMP)
	$(BIN)/python -m sitl_harness.demo --scenario scenarios/scenario_one.toml --uavs 3 --log-dir logs

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m benchmarks.bench_harness
	$(BIN)/python -m benchmarks.bench_raycast
	$(BIN)/python -m benchmarks.bench_physics
	$(BIN)/python -m benchmarks.bench_vision --frames 50 --fp-frames 2000
	$(BIN)/python -m benchmarks.bench_ekf
	$(BIN)/python -m benchmarks.bench_rocksample
	$(BIN)/python -m benchmarks.bench_search
	$(BIN)/python -m benchmarks.bench_mesh
	$(BIN)/python -m benchmarks.bench_campaign

maps: $(STAMP)
	$(BIN)/sitl-harness map scenarios/scenario_one.toml --png docs/scenario_one.png
	$(BIN)/sitl-harness map scenarios/scenario_two.toml --png docs/scenario_two.png

clean:
	rm -rf $(VENV) logs

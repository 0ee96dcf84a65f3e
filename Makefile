# Two commands set everything up on a machine with python3, pip and make:
#   make demo   runs the main job on the built-in default mission
#   make test   runs lint, type checks and the whole test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[companion,sim,studies,dev]'
	@# MAVProxy for the real-client tests, without its GUI dependencies (opencv-python, vtk:
	@# ~700 MB); run non-interactively it needs only pyserial (in the dev extras) beyond ours.
	$(BIN)/pip install --quiet --no-deps 'MAVProxy==1.8.75'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/formation run missions/j3cub-triangle.yaml

lint: $(STAMP)
	$(BIN)/ruff check guidance fdm mavlink_bridge closed_loop formation_cli studies tests benchmarks
	$(BIN)/ruff format --check guidance fdm mavlink_bridge closed_loop formation_cli studies tests benchmarks
	$(BIN)/mypy

test: lint
	$(BIN)/pytest

test-fast: lint
	$(BIN)/pytest -m 'not slow'

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_guidance.py
	$(BIN)/python benchmarks/bench_design.py --max-n 200
	$(BIN)/python benchmarks/bench_fdm.py
	$(BIN)/python benchmarks/bench_sitl.py
	$(BIN)/python benchmarks/bench_node.py
	$(BIN)/python benchmarks/bench_closed_loop.py

clean:
	rm -rf $(VENV) runs .formation-cache

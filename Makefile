# rovertrack: two commands, both idempotent.
#   make demo   set up .venv (and system libraries) and run the main job on the embedded default
#   make test   set up, then lint, type checks and the whole test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch: the CPU build of this version lies on these machines' disk; a plain "torch" would
# download a CUDA build of several GB.
TORCH_VERSION ?= 2.13.0
STAMP := $(VENV)/.installed
PIP := $(BIN)/python -m pip --disable-pip-version-check -q

.PHONY: demo test setup system-deps system-deps-test lint typecheck pytest bench clean

demo: setup
	$(BIN)/python -m rovertrack.demo

test: setup system-deps-test lint typecheck pytest

setup: system-deps $(STAMP)

system-deps:
	@bash scripts/system-deps.sh

system-deps-test:
	@bash scripts/system-deps.sh python3-mrcal chromium

$(STAMP): pyproject.toml Makefile
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install "torch==$(TORCH_VERSION)"
	$(PIP) install -e ".[sim,raw,torch,tune,dev]"
	@touch $(STAMP)

lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck:
	$(BIN)/mypy

pytest:
	$(BIN)/pytest -q

BENCHES = camera_models pointing prediction designation render simulate lk tracking relief

# Every benchmark, one after the other (each wants the machine to itself); tables go to
# docs/benchmarks.md. A single one: make bench BENCHES=tracking
bench: setup
	for b in $(BENCHES); do $(BIN)/python bench/bench_$$b.py --output docs/benchmarks.md || exit 1; done

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache .hypothesis

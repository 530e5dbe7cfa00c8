# One-command entry points. `make test` is what CI runs (.ci/run).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_VERSION ?= 2.13.0

.PHONY: setup setup-rl evaluate test test-slow lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

setup: $(BIN)/python
	$(BIN)/pip install -q -e ".[dev,bench,mpc-ref]"

# torch first, from this machine's CPU wheel, so stable-baselines3 does not pull a CUDA build
setup-rl: setup
	$(BIN)/pip install -q "torch==$(TORCH_VERSION)"
	$(BIN)/pip install -q -e ".[dev,bench,mpc-ref,rl]"

# the main job: the paper's three controllers on the paper scenario -> results/paper/
evaluate: setup
	$(BIN)/python scripts/reproduce_paper.py --out results/paper

test: setup-rl
	$(BIN)/python -m pytest -n 2 -q

test-slow: setup-rl
	$(BIN)/python -m pytest -n 2 -q -m slow

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python scripts/benchmark.py all

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache results

# One-command entry points. `make test` is what CI runs (.ci/run).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# the tested versions (scripts/lock.py writes it; `make lock` after changing pyproject.toml)
CONSTRAINTS ?= constraints.txt
PIP_INSTALL := $(BIN)/pip install -q -c $(CONSTRAINTS)
# must match torch's pin in $(CONSTRAINTS)
TORCH_VERSION ?= 2.13.0

.PHONY: setup setup-rl lock evaluate readme-claims test test-slow lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

setup: $(BIN)/python
	$(PIP_INSTALL) -e ".[dev,bench,mpc-ref]"

# torch first, from this machine's CPU wheel, so stable-baselines3 does not pull a CUDA build
setup-rl: setup
	$(PIP_INSTALL) "torch==$(TORCH_VERSION)"
	$(PIP_INSTALL) -e ".[dev,bench,mpc-ref,rl]"

# rewrite constraints.txt from what setup-rl installed (run after changing pyproject.toml)
lock:
	$(BIN)/python scripts/lock.py --out $(CONSTRAINTS)

# the main job: the paper's three controllers in both variants (and the tracker) on the paper
# scenario, nominal + 10 perturbed situations -> results/paper/ (paper.md, paper.json)
evaluate: setup
	$(BIN)/python scripts/reproduce_paper.py --out results/paper --workers 2

# rewrite the README's claims section from results/paper/paper.json (after `make evaluate`)
readme-claims:
	$(BIN)/python scripts/readme_claims.py results/paper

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

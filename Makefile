# Two set-up commands of a fresh machine: `make run` and `make test` (see README).
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
EXTRAS_RUN  := sim,study
EXTRAS_TEST := sim,speech,web,study,ros,test
export MUJOCO_GL ?= egl

.PHONY: run test test-all lint apt bench venv clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

venv: $(BIN)/python

# System packages the simulation's renderer, the speech tests and the browser tests need.
apt:
	bash .ci/apt.sh

run: venv apt
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS_RUN)]"
	$(BIN)/keylfd study --out report

test: venv apt
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS_TEST)]"
	$(LINT)
	$(BIN)/python -m pytest -q

# make test and the tests it leaves out (marked slow: pyproject.toml's addopts deselects them).
test-all: venv apt
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS_TEST)]"
	$(LINT)
	$(BIN)/python -m pytest -q -m ""

# What `make test` checks before the tests: ruff on everything, mypy on the core (pyproject.toml).
LINT = $(BIN)/ruff check src tests benchmarks examples docs && $(BIN)/mypy
lint: venv
	$(BIN)/python -m pip install -q ruff==0.17.7 mypy==2.4.1
	$(LINT)

bench: venv apt
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS_TEST),bench]"
	$(BIN)/python benchmarks/bench_hmm.py
	$(BIN)/python benchmarks/bench_perception.py
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache

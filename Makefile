# Two commands on a fresh machine: `make demo` and `make test`.
# Each creates .venv when it is missing and installs the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test bench install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/worldmodel warmup
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

install: $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/worldmodel demo -o out

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q

# The standard benchmark set (about 10 minutes on 2 cores); the table lands in out/bench/summary.md.
BENCH := $(BIN)/worldmodel --quiet bench
bench: $(VENV)/.installed
	$(BENCH) corner -o out/bench/corner-sphere --robot sphere:0.05 --problems 10 --runs 2 --time 5
	$(BENCH) corner -o out/bench/corner-panda --robot panda --problems 4 --runs 2 --time 10 --queries 500
	$(BENCH) bowl -o out/bench/bowl-sphere --robot sphere:0.05 --problems 6 --runs 2 --time 5
	$(BENCH) pipe_rack -o out/bench/pipe_rack-sphere --robot sphere:0.05 --problems 6 --runs 2 --time 5
	$(BENCH) mug -o out/bench/mug-sphere --robot sphere:0.02 --problems 6 --runs 2 --time 5
	$(BIN)/python -m planning.bench out/bench/corner-sphere out/bench/corner-panda out/bench/bowl-sphere \
		out/bench/pipe_rack-sphere out/bench/mug-sphere -o out/bench/summary.md

clean:
	rm -rf out build *.egg-info

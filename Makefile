# Two commands on a fresh machine: `make demo` and `make test`.
# Each creates .venv when it is missing and installs the project into it, with the exact
# versions of constraints.txt (the ones the suite is known to pass with; `make constraints`
# refreshes them). pip's own output is the install's progress.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
CONSTRAINTS := constraints.txt
PIP := $(BIN)/python -m pip install --disable-pip-version-check --progress-bar off -c $(CONSTRAINTS)

.PHONY: demo test bench install clean constraints

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(PIP) -e .
	@# byte-code for our own modules (pip compiles site-packages, not an editable source tree):
	@# with PYTHONDONTWRITEBYTECODE set, as here, every command would otherwise compile them again
	$(BIN)/python -m compileall -q worldmodel planning fixtures
	$(BIN)/worldmodel warmup
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) -e ".[test]"
	touch $@

install: $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/worldmodel demo -o out

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q

# The standard benchmark set (its progress lines on stderr); the table lands in out/bench/summary.md.
BENCH := $(BIN)/worldmodel bench
bench: $(VENV)/.installed
	$(BENCH) corner -o out/bench/corner-sphere --robot sphere:0.05 --problems 10 --runs 2 --time 5
	$(BENCH) corner -o out/bench/corner-panda --robot panda --problems 4 --runs 2 --time 10 --queries 500
	$(BENCH) bowl -o out/bench/bowl-sphere --robot sphere:0.05 --problems 6 --runs 2 --time 5
	$(BENCH) pipe_rack -o out/bench/pipe_rack-sphere --robot sphere:0.05 --problems 6 --runs 2 --time 5
	$(BENCH) mug -o out/bench/mug-sphere --robot sphere:0.02 --problems 6 --runs 2 --time 5
	$(BIN)/python -m planning.bench out/bench/corner-sphere out/bench/corner-panda out/bench/bowl-sphere \
		out/bench/pipe_rack-sphere out/bench/mug-sphere -o out/bench/summary.md

# Refresh constraints.txt: the newest versions the package's ranges allow, in a venv of
# their own, kept only if the whole suite passes with them (then `git diff constraints.txt`).
REFRESH := .venv-refresh
constraints:
	rm -rf $(REFRESH)
	$(PYTHON) -m venv $(REFRESH)
	$(REFRESH)/bin/python -m pip install --disable-pip-version-check --progress-bar off --upgrade pip
	$(REFRESH)/bin/python -m pip install --disable-pip-version-check --progress-bar off -e ".[test]"
	$(REFRESH)/bin/python -m pytest -q -p no:cacheprovider
	{ echo "# Exact versions the test suite passed with (make constraints, $$(date -u +%F), Python $$($(REFRESH)/bin/python -c 'import platform; print(platform.python_version())'))."; \
	  $(REFRESH)/bin/python -m pip freeze --all --exclude-editable | grep -viE '^(worldmodel|-e |setuptools==|wheel==)'; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)
	rm -rf $(REFRESH)

clean:
	rm -rf out build *.egg-info

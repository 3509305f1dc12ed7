# OHRC DEM Studio: `make demo` runs the app on its embedded default, `make test` runs the tests.
# Both install what they need first: Debian packages where missing, then a virtual
# environment in .venv with the project and its development extras.
# `make test` also starts a throwaway PostgreSQL on loopback for the job queue tests.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench install system-deps clean

demo: install
	$(VENV)/bin/ohrc demo

test: install
	sh scripts/postgres-test.sh $(PY) -m pytest -q

# The stereo benchmark's peer, Pandora, gets an environment of its own: it and its
# dependencies install a top-level `tests` package that would shadow this project's tests.
BENCH_VENV := .venv-bench

bench: install
	$(PY) -m pytest -q tests/bench -p no:cacheprovider -s
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install -q --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install -q -e '.[bench]'
	$(BENCH_VENV)/bin/ohrc bench stereo

install: system-deps $(STAMP)

system-deps:
	@sh scripts/system-deps.sh

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) build *.egg-info

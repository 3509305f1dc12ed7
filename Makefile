# OHRC DEM Studio: `make demo` runs the app on its embedded default, `make test` runs the tests
# (after `make lint`: ruff and mypy over the Python code, eslint and tsc over the front end).
# Both install what they need first: Debian packages where missing, then a virtual
# environment in .venv with the project and its development extras.
# `make test` also starts a throwaway PostgreSQL on loopback for the job queue tests.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# CNES demcompare, whose figures the validation tests compare with ours, lives in its own
# environment: it installs top-level `tests` and `report` packages that would shadow ours.
PEERS_VENV := .venv-peers
PEERS_STAMP := $(PEERS_VENV)/.installed

.PHONY: demo test lint bench install system-deps clean FORCE

# The web front end (web/dist, served by the app): npm ci when the lock file changes, a
# build when a source does (stamp files, so an unchanged front end costs nothing).
WEB_STAMP := web/dist/.built
WEB_SOURCES := $(shell find web/src -type f) $(wildcard web/*.html web/*.json web/*.ts)

demo: install $(WEB_STAMP)
	$(VENV)/bin/ohrc demo

test: install lint $(WEB_STAMP) $(PEERS_STAMP)
	cd web && npm test
	OHRC_DEMCOMPARE_PYTHON=$(CURDIR)/$(PEERS_VENV)/bin/python sh scripts/postgres-test.sh $(PY) -m pytest -q

# tsc checks the front end against the API types generated from the server's OpenAPI document.
lint: install web/node_modules/.installed web/src/api/schema.d.ts
	$(VENV)/bin/ruff check pipeline server tests scripts
	$(VENV)/bin/ruff format --check pipeline server tests scripts
	$(VENV)/bin/mypy
	cd web && npm run lint

$(PEERS_STAMP):
	$(PYTHON) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/python -m pip install -q --upgrade pip
	$(PEERS_VENV)/bin/python -m pip install -q demcompare==0.6.1
	touch $@

web/node_modules/.installed: web/package-lock.json
	cd web && npm ci --no-audit --no-fund
	touch $@

# The front end's API types come from the server's OpenAPI document, made at every build
# (scripts/openapi.py rewrites it only when it changed, so an unchanged API costs nothing).
web/openapi.json: $(STAMP) FORCE
	$(PY) scripts/openapi.py $@

web/src/api/schema.d.ts: web/openapi.json web/node_modules/.installed
	cd web && npm run generate

$(WEB_STAMP): web/node_modules/.installed web/src/api/schema.d.ts $(WEB_SOURCES)
	cd web && npm run build
	touch $@

FORCE:

# The stereo benchmark's peer, Pandora, gets an environment of its own: it and its
# dependencies install a top-level `tests` package that would shadow this project's tests.
BENCH_VENV := .venv-bench

bench: install
	$(PY) -m pytest -q tests/bench -p no:cacheprovider -s
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install -q --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install -q -e '.[bench]'
	$(BENCH_VENV)/bin/ohrc bench stereo
	$(BENCH_VENV)/bin/ohrc bench align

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

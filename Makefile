# OHRC DEM Studio: `make demo` runs the app on its embedded default, `make test` runs the tests.
# Both install what they need first: Debian packages where missing, then a virtual
# environment in .venv with the project and its development extras.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench install system-deps clean

demo: install
	$(VENV)/bin/ohrc demo

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) -m pytest -q tests/bench -p no:cacheprovider -s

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

# `make up` runs the whole tour guide; `make test` runs every test. Both bootstrap .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TESTSTAMP := $(VENV)/.installed-test
BENCHSTAMP := $(VENV)/.installed-bench

.PHONY: up down status test lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(TESTSTAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@ $(STAMP)

up: $(STAMP)
	$(BIN)/rhino up

down: $(STAMP)
	$(BIN)/rhino down

status: $(STAMP)
	$(BIN)/rhino status

/usr/bin/chromium:
	@echo "installing Debian's chromium for the browser tests"
	(apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium) > /tmp/rhino-chromium-install.log 2>&1 \
	  || (tail -20 /tmp/rhino-chromium-install.log; exit 1)

test: $(TESTSTAMP) /usr/bin/chromium
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest

lint: $(TESTSTAMP)
	$(BIN)/python -m ruff check .

$(BENCHSTAMP): pyproject.toml $(TESTSTAMP)
	$(BIN)/python -m pip install -q -e '.[test,bench]'
	touch $@

bench: $(BENCHSTAMP)
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b | tail -1; done

clean:
	rm -rf var .pytest_cache

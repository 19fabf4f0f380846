# `make up` runs the whole tour guide; `make test` runs every test. Both bootstrap .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TESTSTAMP := $(VENV)/.installed-test
LOCK := requirements.lock

.PHONY: up down status test lint bench clean lock

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# Installs take the exact versions of $(LOCK) (`make lock` refreshes it from pyproject.toml).
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install -q -c $(LOCK) -e .
	touch $@

$(TESTSTAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install -q -c $(LOCK) -e '.[test]'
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

bench: $(TESTSTAMP)
	$(BIN)/python -m pip install -q -c $(LOCK) -e '.[test,bench]'
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b | tail -1; done

# A fresh venv resolves pyproject.toml's ranges (runtime, test and bench extras) anew and pins what it got.
lock:
	rm -rf var/lock-venv
	$(PY) -m venv var/lock-venv
	var/lock-venv/bin/python -m pip install -q --upgrade pip
	var/lock-venv/bin/python -m pip install -q -e '.[test,bench]'
	(echo "# Exact versions for make up / make test; refresh with make lock."; \
	  var/lock-venv/bin/python -m pip freeze --exclude-editable | grep -v '^-e ' | sort -f) > $(LOCK)
	rm -rf var/lock-venv

clean:
	rm -rf var .pytest_cache

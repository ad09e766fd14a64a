# spfactory: `make demo` and `make test` set themselves up (`make setup`) on a fresh machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The stamp changes when the dependencies do, so a second `make setup` installs nothing.
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml scripts/setup.sh | sha1sum | cut -c1-12)

.PHONY: setup demo test test-fast bench lint schema clean

setup: $(STAMP)

$(STAMP):
	@scripts/setup.sh $(PYTHON) $(VENV)
	@rm -f $(VENV)/.installed-* && touch $@

demo: setup
	$(BIN)/spfactory render-sim recipes/sim-demo.yaml
	$(BIN)/spfactory show out/sim-demo

test: setup
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

bench: setup
	$(BIN)/python bench/run.py

lint: setup
	$(BIN)/ruff check spfactory tests bench
	$(BIN)/ruff format --check spfactory tests bench

schema: setup
	$(BIN)/spfactory schema

clean:
	rm -rf out .pytest_cache

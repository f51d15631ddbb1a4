# Two commands on a fresh machine: `make demo` and `make test` (README.md).
VENV   := .venv
PY     := $(VENV)/bin/python
PBD    := $(VENV)/bin/pbd
STAMP  := $(VENV)/.installed

.PHONY: demo test lint ui

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PBD) demo

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# The data directory and the Dagster instance `pbd materialize` uses too (<data>/.dagster).
DATA   := $(or $(PBD_DATA),data)

ui: $(STAMP)
	mkdir -p $(DATA)/.dagster
	PBD_DATA=$(DATA) DAGSTER_HOME=$${DAGSTER_HOME:-$(abspath $(DATA))/.dagster} $(VENV)/bin/dagster dev

# Two commands on a fresh machine: `make demo` and `make test` (README.md). `make lint`: ruff and
# pyright (basic mode, [tool.pyright] in pyproject.toml).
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
	$(VENV)/bin/pyright

ui: $(STAMP)
	$(VENV)/bin/dagster dev -m assets.definitions

# Two commands on a fresh machine: `make demo` and `make test` (README.md). `make lint`: ruff and
# pyright (basic mode, [tool.pyright] in pyproject.toml).
VENV   := .venv
PY     := $(VENV)/bin/python
PBD    := $(VENV)/bin/pbd
STAMP  := $(VENV)/.installed

.PHONY: demo test lint ui web lock

# The worker web app (pbd/web/frontend): npm ci when the lock changes, esbuild when a source does.
FRONTEND := pbd/web/frontend
NPM_STAMP := $(FRONTEND)/node_modules/.ci-installed
WEB_STAMP := $(FRONTEND)/dist/.built
WEB_SOURCES := $(wildcard $(FRONTEND)/src/*) $(wildcard $(FRONTEND)/pages/*) $(FRONTEND)/build.mjs

# The lock (requirements.lock: every dependency pinned) when present, so two installs get the same
# versions; then the project itself, editable, without resolving again. `make lock` remakes the
# lock after a change of pyproject.toml, pinned to what this venv has (the versions tested).
LOCK   := $(wildcard requirements.lock)

$(STAMP): pyproject.toml $(LOCK)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(if $(LOCK),$(PY) -m pip install --quiet -r $(LOCK) && $(PY) -m pip install --quiet --no-deps -e '.[dev]',$(PY) -m pip install --quiet -e '.[dev]')
	touch $(STAMP)

lock: $(STAMP)
	$(PY) -m pip install --quiet uv
	$(PY) -m pip freeze --exclude-editable | grep -v " @ " > $(VENV)/.constraints.txt
	$(VENV)/bin/uv pip compile pyproject.toml --extra dev --python-version 3.11 --no-header \
	  --annotation-style line -c $(VENV)/.constraints.txt -o requirements.lock.new
	sed -i 's|, -c $(VENV)/.constraints.txt||; s| -c $(VENV)/.constraints.txt,||; s|  # via -c $(VENV)/.constraints.txt$$||' requirements.lock.new
	{ sed -n '1,3p' requirements.lock 2>/dev/null; echo; cat requirements.lock.new; } > requirements.lock
	rm requirements.lock.new

$(NPM_STAMP): $(FRONTEND)/package.json $(FRONTEND)/package-lock.json
	cd $(FRONTEND) && npm ci --no-audit --no-fund --loglevel=error
	touch $(NPM_STAMP)

$(WEB_STAMP): $(NPM_STAMP) $(WEB_SOURCES)
	cd $(FRONTEND) && node build.mjs
	touch $(WEB_STAMP)

web: $(WEB_STAMP)

demo: $(STAMP) web
	$(PBD) demo

# In parallel on every core (pytest-xdist); tests/conftest.py groups the tests of each costly
# fixture onto one worker and starts the longest groups first. `pytest` alone (no -n) runs the
# same tests in one process. Bytecode is cached even where the shell sets
# PYTHONDONTWRITEBYTECODE (this machine's does): else every Python process of the suite (xdist
# workers, `pbd` subprocesses, spawned pool and writer processes) compiles the project's modules
# again from a clean clone (all 188 of them: ~1.4 s of CPU; pytest rewrites the test modules too).
test: $(STAMP) web
	PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -n auto --dist loadgroup --no-loadscope-reorder

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pyright

# The data directory and the Dagster instance `pbd materialize` uses too (<data>/.dagster).
DATA   := $(or $(PBD_DATA),data)

ui: $(STAMP)
	mkdir -p $(DATA)/.dagster
	PBD_DATA=$(DATA) DAGSTER_HOME=$${DAGSTER_HOME:-$(abspath $(DATA))/.dagster} $(VENV)/bin/dagster dev

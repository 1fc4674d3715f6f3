# simxval: `make run` and `make test` do everything on a fresh machine (they create .venv when missing).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install bytecode run test test-fast lint docs bench audit clean

install: $(STAMP)

# the project's own modules compiled once (pip compiles the installed packages, not an editable install's sources):
# with PYTHONDONTWRITEBYTECODE set (it is on this project's machines), every process would otherwise compile them
# at import (0.12 s a process start here); a module edited since is compiled at import as before
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q harness plants controllers simxval > /dev/null

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -c constraints.txt -e '.[test,docs]'
	$(BIN)/python -m compileall -q -j 0 $(VENV)/lib > /dev/null  # on every core: pip compiles on one (20 s)
	touch $(STAMP)

run: bytecode
	$(BIN)/simxval run paper --out reports/paper --no-report
	$(BIN)/simxval converge paper:fig1:computed_torque:0 --levels 4 --out reports/paper/converge
	$(BIN)/simxval report reports/paper

# -n 2: the suite's files spread over two processes (this machine has two cores); a file's tests stay together, so
# a module's fixture (one experiment run shared by its tests) runs once
test: bytecode
	$(BIN)/python -m pytest -n 2 --dist loadfile

# the edit-test loop: everything but the tests marked slow (tests/conftest.py SLOW_FILES); CI runs `make test`
test-fast: bytecode
	$(BIN)/python -m pytest -n 2 --dist loadfile -m "not slow" -q

# the style CI checks before the tests: ruff's lint rules and formatter (pyproject.toml [tool.ruff])
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# the documentation site in site/ (open site/index.html; nothing is fetched from the network to build or view it)
docs: $(STAMP)
	$(BIN)/python -m harness.spec.schema_doc --check
	$(BIN)/mkdocs build --strict --quiet
	$(BIN)/python tools/check_offline_site.py site

bench: bytecode
	$(BIN)/simxval bench

audit: $(STAMP)
	$(BIN)/simxval audit

clean:
	rm -rf $(VENV) .pytest_cache site

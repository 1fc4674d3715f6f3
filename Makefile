# simxval: `make run` and `make test` do everything on a fresh machine (they create .venv when missing).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the installer's own version (not a dependency of the project, so not in constraints.txt)
UV_VERSION := 0.13.15

.PHONY: install run test test-fast lint docs bench audit clean

install: $(STAMP)

# Python's own bytecode cache for everything make runs. This project's machines set PYTHONDONTWRITEBYTECODE, with
# which every process compiles every module it imports again (the project's own: 0.12 s a process start; pandas,
# matplotlib and the engines far more); unexported, a module is compiled once, when first imported, and kept in its
# __pycache__, as on any machine without that setting
unexport PYTHONDONTWRITEBYTECODE

# uv installs the pinned set (constraints.txt) from PyPI, downloading and unpacking in parallel: 6.6 s on a 2-core
# machine with an empty cache, against 31 s for pip install (the same 127 packages and versions). uv does not read
# pip's configuration: where it cannot install (a registry only pip is set up for), pip installs the same set
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	( $(BIN)/python -m pip install --quiet uv==$(UV_VERSION) \
	  && $(BIN)/uv pip install --quiet --python $(BIN)/python -c constraints.txt -e '.[test,docs]' ) \
	  || $(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,docs]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/simxval run paper --out reports/paper --no-report
	$(BIN)/simxval converge paper:fig1:computed_torque:0 --levels 4 --out reports/paper/converge
	$(BIN)/simxval report reports/paper

# -n 2: the suite's files spread over two processes (this machine has two cores); a file's tests stay together, so
# a module's fixture (one experiment run shared by its tests) runs once
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile

# the edit-test loop: everything but the tests marked slow (tests/conftest.py SLOW_FILES); CI runs `make test`
test-fast: $(STAMP)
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

bench: $(STAMP)
	$(BIN)/simxval bench

audit: $(STAMP)
	$(BIN)/simxval audit

clean:
	rm -rf $(VENV) .pytest_cache site

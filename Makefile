# simxval: `make run` and `make test` do everything on a fresh machine (they create .venv when missing).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run test docs bench audit clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,docs]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/simxval run paper --out reports/paper --no-report
	$(BIN)/simxval converge paper:fig1:computed_torque:0 --levels 4 --out reports/paper/converge
	$(BIN)/simxval report reports/paper

test: $(STAMP)
	$(BIN)/python -m pytest

# the documentation site in site/ (open site/index.html; nothing is fetched from the network to build or view it)
docs: $(STAMP)
	$(BIN)/python -m harness.schema_doc --check
	$(BIN)/mkdocs build --strict --quiet
	$(BIN)/python tools/check_offline_site.py site

bench: $(STAMP)
	$(BIN)/simxval bench

audit: $(STAMP)
	$(BIN)/simxval audit

clean:
	rm -rf $(VENV) .pytest_cache site

# geovo: `make demo` runs the main job on an embedded default, `make test` runs the tests.
# Both create .venv and install the project into it when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
GEOVO_DATA ?= $(abspath ../shared/data)
export GEOVO_DATA

.PHONY: all install test lint demo bench clean

all: test

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "geovo needs Python >= 3.11, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -n auto --dist loadfile

demo: $(STAMP)
	$(BIN)/python -m geovo.demo

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do \
	  if [ "$$b" = benchmarks/bench_vs_libviso2.py ]; then \
	    if [ -z "$(LIBVISO2)" ]; then echo "== $$b skipped (make bench LIBVISO2=path/to/viso_bench runs it)"; continue; fi; \
	    echo "== $$b"; $(BIN)/python $$b --libviso2 "$(LIBVISO2)" || exit 1; continue; \
	  fi; \
	  echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) results .pytest_cache

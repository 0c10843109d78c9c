# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create their own virtual environment in .venv from pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck system-deps bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/teleop demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

system-deps:
	bash tools/system-deps.sh

test: system-deps lint typecheck
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m bench.bench_tick
	$(BIN)/python -m bench.bench_codec
	$(BIN)/python -m bench.bench_laser
	$(BIN)/python -m bench.bench_closed_loop
	$(BIN)/python -m bench.bench_link
	$(BIN)/python -m bench.bench_slave_loop

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache

# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create their own virtual environment in .venv from pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The per-tick modules compiled with mypyc (common/native.py); the manifest is the build's stamp.
NATIVE := common/_native.json
NATIVE_SOURCES := $(shell $(PYTHON) tools/native.py sources)
# Python caches the project's bytecode (and pytest its rewritten test modules) in __pycache__
# even where the environment says not to: with PYTHONDONTWRITEBYTECODE set, each of the
# suite's few hundred processes compiled every module it imports from source again, and
# each pytest worker rewrote every test module (collection 8.3 s -> 1-2 s a worker).
unexport PYTHONDONTWRITEBYTECODE

.PHONY: demo test stress-test lint typecheck system-deps bench clean native clean-native

$(STAMP): pyproject.toml
	$(PYTHON) -m venv --without-pip $(VENV)
	bash tools/install.sh $(BIN)/python '.[test]' $(PYTHON)
	touch $(STAMP)

$(NATIVE): $(STAMP) tools/native.py common/native.py $(NATIVE_SOURCES)
	$(BIN)/python tools/native.py build

native: $(NATIVE)

clean-native:
	$(PYTHON) tools/native.py clean

demo: $(NATIVE)
	$(BIN)/teleop demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

system-deps:
	bash tools/system-deps.sh

# The checks before the tests run side by side (apt, ruff + mypy, the C compiler); then the
# tests in two runs: all but the browser's and the solo ones, spread over workers
# (pyproject.toml: -n, groups), then those one at a time. A Chromium without a GPU draws in
# software and needs a core to itself: beside the other tests its page stalls for seconds,
# which the deadman rightly treats as a frozen tab; a solo test loads the box on purpose
# (tests/integration/test_faults.py: shutdowns under load). Each run prints its slowest tests;
# both always run, and make fails if either did.
test:
	$(MAKE) --no-print-directory -j3 system-deps lint typecheck native
	$(BIN)/python tools/native.py status --quiet
	@rc=0; \
	echo "$(BIN)/python -m pytest -m 'not browser and not solo'"; \
	$(BIN)/python -m pytest -m "not browser and not solo" || rc=$$?; \
	echo "$(BIN)/python -m pytest -m 'browser or solo' -n 0"; \
	$(BIN)/python -m pytest -m "browser or solo" -n 0 || rc=$$?; \
	exit $$rc

# CI three times in a row in fresh clones of HEAD, one core kept busy (docs/performance.md, CI).
stress-test:
	tools/ci-under-load 3

bench: $(NATIVE)
	$(BIN)/python -m bench.bench_tick
	$(BIN)/python -m bench.bench_codec
	$(BIN)/python -m bench.bench_laser
	$(BIN)/python -m bench.bench_closed_loop
	$(BIN)/python -m bench.bench_link
	$(BIN)/python -m bench.bench_slave_loop

clean: clean-native
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache

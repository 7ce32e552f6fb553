# `make demo`, `make test` (the whole suite: unit tests on 2 pytest-xdist workers, then the
# integration tests in one process) and `make test-fast` (all but the tests marked slow, on
# 2 workers; FAST_JOBS=0 runs either in one process). Each creates or
# refreshes .venv only when pyproject.toml changed since the last install.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DEMO_EPISODES ?= 40
FAST_JOBS ?= 2

# The kernels compiled ahead of time (shared/kernels.py): again whenever a source changed.
KERNELS := shared/compiled_kernels.json
KERNEL_SOURCES := $(shell find shared services rtmba -name '*.py')

.PHONY: demo test test-fast lint typecheck install kernels clean

install: $(STAMP) $(KERNELS)

kernels: $(KERNELS)

$(KERNELS): $(STAMP) $(KERNEL_SOURCES)
	$(BIN)/python -m rtmba.build_kernels

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP) $(KERNELS)
	$(BIN)/rtmba run --env taxi --agent rmax --episodes $(DEMO_EPISODES) --rollouts 1 --seed 1

# The unit tests on $(FAST_JOBS) workers; the integration tests one at a time, since their
# real-time checks want the machine's CPUs to themselves.
test: $(STAMP) $(KERNELS)
	$(BIN)/python -m pytest -q -n $(FAST_JOBS) tests/unit
	$(BIN)/python -m pytest -q tests/integration

test-fast: $(STAMP) $(KERNELS)
	$(BIN)/python -m pytest -q -m "not slow" -n $(FAST_JOBS)

lint: $(STAMP)
	$(BIN)/ruff check .

# mypy on shared/ and services/ (settings and the modules left out for now: pyproject.toml)
typecheck: $(STAMP)
	$(BIN)/mypy

clean:
	rm -rf $(VENV) runs shared/compiled_kernels*

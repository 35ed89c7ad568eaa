# One entry point for developers and CI: `make run` and `make test` each create
# the environment they need from requirements.lock (pinned) before they start.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
UV_VERSION := 0.13.14
STAMP := $(VENV)/.installed

.PHONY: run test test-rig check lint typecheck unit bench design clean

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	touch $(STAMP)

run: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/biartic up

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	OPENBLAS_NUM_THREADS=1 $(BIN)/pytest -m "not rig_timing"

# The emulated CAN rig across processes (tests marked rig_timing): faults latched within
# 5 ms, a walk tracked within 1.2x, the console walking it. A drill the machine stalled is
# void; on a VM whose stalls void every attempt they skip, and at times they fail for the
# machine, so `make test` leaves them.
test-rig: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/pytest -m rig_timing

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

unit: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/pytest -m "not slow"

# The opensourceleg SDK, for the side-by-side loop of bench/osl_loop.py, in a venv of its
# own: opensourceleg 3.5.0 pins numpy<2, the project needs numpy 2. Order-only on $(STAMP)
# (for uv), so rebuilding the main venv does not rebuild this one.
OSL_VENV := .venv-osl
OSL_VERSION := 3.5.0
OSL_STAMP := $(OSL_VENV)/.installed-$(OSL_VERSION)

$(OSL_STAMP): | $(STAMP)
	$(PYTHON) -m venv $(OSL_VENV)
	$(BIN)/uv pip install --quiet --python $(OSL_VENV)/bin/python opensourceleg==$(OSL_VERSION)
	touch $(OSL_STAMP)

bench: $(STAMP) $(OSL_STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m bench

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache

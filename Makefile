# `make demo` and `make test` build their own virtual environment on a fresh machine.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean clean-kernels sweep-safety prove-decades same-bits

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev,ray]'
	@if $(BIN)/python -m pip list 2>/dev/null | grep -qi '^nvidia-'; then echo "error: a CUDA build of torch was installed; pin torch==2.13.0" >&2; exit 1; fi
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lanechange demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/lanechange bench

# The safety check's soundness sweep (long; not in CI): see scripts/sweep_safety.py.
sweep-safety: $(STAMP)
	nice -n 10 $(BIN)/python scripts/sweep_safety.py $(SWEEP_ARGS)

# The control parse's decade table against numpy for every float32 in (0, 1e6) (about 4
# minutes; not in CI): see scripts/prove_control_decades.py.
prove-decades: $(STAMP)
	nice -n 10 $(BIN)/python scripts/prove_control_decades.py

# Every lap and traffic tick the same bits as before a speed change (a few minutes; not in CI):
# compare the two ALL / all lines with the same target run on the earlier tree, on this host
# (the lap fingerprint depends on the host: README, Speed, round twelve).
same-bits: $(STAMP)
	nice -n 10 $(BIN)/python scripts/lap_fingerprint.py | tail -2
	nice -n 10 $(BIN)/python scripts/traffic_digest.py | tail -1

# numba's cache of compiled kernels (*.nbi, *.nbc in __pycache__) is checked against the
# kernel's own source file only: after editing a module that a kernel imports constants or
# helpers from, drop the cache so that every kernel compiles again.
clean-kernels:
	find bridge planner agent mock_sim lanechange -name '*.nb[ic]' -delete

clean: clean-kernels
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis

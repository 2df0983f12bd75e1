# Two entry points: `make demo` (the main job) and `make test`. Both bootstrap .venv if missing.
# torch is installed first and pinned, so pip never pulls a multi-GB CUDA build on a CPU machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.installed

.PHONY: venv demo test test-slow lint format clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/midas demo

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

# ruff: lint (pyproject's [tool.ruff]) and the formatter's check; `make format` rewrites the files.
lint: $(STAMP)
	$(BIN)/python -m ruff check src tests benchmarks
	$(BIN)/python -m ruff format --check src tests benchmarks

format: $(STAMP)
	$(BIN)/python -m ruff check --fix src tests benchmarks
	$(BIN)/python -m ruff format src tests benchmarks

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "slow or browser"

clean:
	rm -rf $(VENV) reports .cache

# `make demo`: set everything up, then run the demo.  `make test`: set everything up, then run all tests.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
TORCH  := $(shell grep -o '"torch==[^"]*"' pyproject.toml | tr -d '"')
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	@sh scripts/setup_system.sh
	$(BIN)/lopf demo

test: $(STAMP)
	@sh scripts/setup_system.sh --test
	$(BIN)/ruff check lopf tests scripts training
	$(BIN)/ruff format --check lopf tests scripts training
	$(BIN)/python -m pytest

bench: $(STAMP)
	@sh scripts/setup_system.sh
	$(BIN)/python scripts/bench_io.py
	$(BIN)/python scripts/bench_sim.py

clean:
	rm -rf $(VENV) build *.egg-info

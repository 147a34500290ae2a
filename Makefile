# msx: the pipeline as make targets. `make help` lists them.
.DEFAULT_GOAL := help
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
MSX := $(BIN)/msx
STAMP := $(VENV)/.installed
OUT ?= out
# Keep numpy's BLAS from spinning beside torch's threads (DESIGN.md, speed facts).
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: help venv test test-all demo clean bench

help: ## List the targets
	@grep -E '^[a-zA-Z_/.%-]+:.*?## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | awk -F'\t' '{printf "  \033[1m%-16s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip 2>&1 | grep -v "is ignored" || true
	$(BIN)/python -m pip install -q -e '.[test]' 2>&1 | grep -vE "is ignored|^\s*$$" || true
	$(BIN)/python -c "import magsuture, torch, cv2, h5py, sklearn" 
	@touch $(STAMP)

venv: $(STAMP) ## Create .venv and install msx with its test extras (idempotent)

test: $(STAMP) ## Run the fast test suite
	$(BIN)/python -m pytest -q

test-all: $(STAMP) ## Run every test, slow ones included
	MSX_SLOW=1 $(BIN)/python -m pytest -q

demo: $(STAMP) ## Run the main job end to end on the shipped defaults
	bash scripts/demo.sh $(OUT)/demo

bench: $(STAMP) ## Measure speed and memory; results go to BENCHMARKS.md by hand
	$(BIN)/python benchmarks/run.py --out $(OUT)/bench

clean: ## Remove generated outputs (not the venv)
	rm -rf $(OUT)

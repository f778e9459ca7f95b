# DeepSight workbench. `make demo` and `make test` set themselves up from a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The local CPU wheel on the dev/CI machines; installed only when the venv has no torch,
# so a GPU user's own torch (installed first) is kept.
TORCH_SPEC ?= torch==2.13.0
STAMP  := $(VENV)/.deepsight-installed

.PHONY: setup test test-slow lint demo clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install "$(TORCH_SPEC)"
	$(BIN)/pip install -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

test: setup
	$(BIN)/ruff check src tests
	$(BIN)/python -m pytest

test-slow: setup
	$(BIN)/python -m pytest -m slow

lint: setup
	$(BIN)/ruff check src tests

demo: setup
	$(BIN)/python -m deepsight.metrics.synthetic runs/demo/sample
	$(BIN)/python -m deepsight.metrics runs/demo/sample/results --metric-dir runs/demo/sample/metric --routes 5

clean:
	rm -rf runs outputs multirun wandb lightning_logs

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

# The main job on the embedded default: the expert closed-loop on dev10 (scored as
# Bench2Drive), the full DeepSight model trained on the embedded world's clips (collected,
# annotated, pretrained and cached on first use), then that model driving dev10 closed
# loop. See the README for what each part takes.
demo: setup
	$(BIN)/python -m deepsight.evaluate agent=expert routes=dev10 video=none
	$(BIN)/python -m deepsight.train +ablation=full
	$(BIN)/python -m deepsight.evaluate agent=deepsight agent.run=runs/train/full/seed0 routes=dev10

clean:
	rm -rf runs outputs multirun wandb lightning_logs

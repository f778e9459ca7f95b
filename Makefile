# DeepSight workbench. `make demo` and `make test` set themselves up from a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The local CPU wheel on the dev/CI machines; installed only when the venv has no torch,
# so a GPU user's own torch (installed first) is kept.
TORCH_SPEC ?= torch==2.13.0
STAMP  := $(VENV)/.deepsight-installed

.PHONY: setup test test-slow lint data demo sweeps reports clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install "$(TORCH_SPEC)"
	$(BIN)/pip install -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

test: setup
	$(BIN)/ruff check src tests
	$(BIN)/lint-imports
	$(BIN)/python -m pytest

test-slow: setup
	$(BIN)/python -m pytest -m slow

lint: setup
	$(BIN)/ruff check src tests
	$(BIN)/lint-imports

# The default recipe's data: the expert's clean and DART-noised clips (collected when the
# clips folder is empty), then two DAgger rounds on other training routes: the model
# trained on the clips so far drives, the expert takes over after its infractions and
# stalls (deepsight.sim.dagger) and labels every frame with its plan, and the roll-outs
# join the clips. Every ablation row trains on the aggregate. Each step skips what is
# already there.
DAGGER1 := routes=train routes.generate.seeds_per_scenario=4 routes.generate.seed_start=300000 \
	routes.generate.id_start=300000
DAGGER2 := routes=train routes.generate.seeds_per_scenario=8 routes.generate.seed_start=500000 \
	routes.generate.id_start=500000
# (A round's driver is trained once: after its roll-outs join the clips it is no longer
# the run that config and clips would make, so training it again would be refused.)
data: setup
	test -f runs/train/dagger_round0/seed0/results.json || $(BIN)/python -m deepsight.train +ablation=full name=dagger_round0
	$(BIN)/python -m deepsight.sim.collect $(DAGGER1) driver=runs/train/dagger_round0/seed0 workers=2
	test -f runs/train/dagger_round1/seed0/results.json || $(BIN)/python -m deepsight.train +ablation=full name=dagger_round1
	$(BIN)/python -m deepsight.sim.collect $(DAGGER2) driver=runs/train/dagger_round1/seed0 workers=2

# The main job at demo size (conf/size/demo.yaml, about 10 minutes here): collect one
# expert clip per scenario type, train the full model briefly, drive it, the expert and
# constant speed on dev10, and write their table (runs/demo/reports/demo.md). Its data
# and runs live in data/demo and runs/demo; run again, it reuses what is there.
demo: setup
	$(BIN)/python -m deepsight.sweep -m --config-dir sweeps/demo --config-name demo
	$(BIN)/python -m deepsight.reports --sweeps sweeps/demo --runs runs/demo --out runs/demo/reports
	cat runs/demo/reports/demo.md

# Paper tables: one Hydra multirun per sweeps/<table>.yaml (rows x seeds; each job trains
# what is missing and drives it closed loop into the run's results.json), then the tables
# from every record. SIZE picks conf/size/<size>.yaml for every row: small (the laptop
# recipe, three seeds), smoke (seconds per row, one seed, two routes: `make sweeps reports
# SIZE=smoke`, about 3 minutes, into runs/smoke), paper (GPUs; see conf/size/paper.yaml).
# `make sweep-world_model ARGS="hydra/launcher=slurm_gpu ..."` passes overrides on; a
# killed sweep started again does only what is missing. Each sweep first prints what it
# has left and its expected wall time; `make plan-world_model` prints only that.
SIZE   ?= small
SIZE_DIR := $(if $(filter smoke demo,$(SIZE)),/$(SIZE))
TABLES := $(basename $(notdir $(wildcard sweeps/*.yaml)))
sweep-%: setup
	$(BIN)/python -m deepsight.sweep -m --config-dir sweeps --config-name $* size=$(SIZE) $(ARGS)

plan-%: setup
	$(BIN)/python -m deepsight.sweep_plan --config-dir sweeps --config-name $* size=$(SIZE) $(ARGS)

# latency last: its adaptive row reads the CoT rate of the main table's `full` on eval;
# nuscenes needs the nuScenes data (not collected here): `make sweep-nuscenes` by hand
sweeps: $(addprefix sweep-,$(filter-out latency nuscenes,$(TABLES))) sweep-latency

# Every table of reports/ (runs/<size>/reports for smoke) from the records that exist
# (fast: nothing is trained or driven); a cell without records says why. The records
# themselves are kept in reports/records (deepsight.reports.keep: every results.json a
# table reads, copied from runs/), which is committed: a fresh clone without runs/ rebuilds
# the same tables from them.
reports: setup
	$(if $(SIZE_DIR),,$(BIN)/python -m deepsight.reports.keep --runs runs --store reports/records)
	$(BIN)/python -m deepsight.reports --sweeps sweeps --runs $(if $(SIZE_DIR),runs$(SIZE_DIR),reports/records) \
		--size $(SIZE) --out $(if $(SIZE_DIR),runs$(SIZE_DIR)/reports,reports)
	# the world-prediction figure needs the run's checkpoint and caches: made where they are
	if [ -f runs$(SIZE_DIR)/train/full/seed0/results.json ]; then $(BIN)/python -m deepsight.reports.world_figure \
		runs$(SIZE_DIR)/train/full/seed0 --out $(if $(SIZE_DIR),runs$(SIZE_DIR)/reports,reports)/world_prediction.png; fi

clean:
	rm -rf runs outputs multirun wandb lightning_logs

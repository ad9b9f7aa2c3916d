# Packing cell: `make demo` runs the main job, `make test` the test suite; both set the machine up first.
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out/demo
# The thesis's packing order (section 3.6).
DEMO_ITEMS ?= sugar_box,apple,bleach_cleanser,pudding_box,chips_can,peach,orange

# Training data (issue: interaction data at scale): scenes per dataset, 16 trials each, 2 workers.
DATA_SCENES ?= 2000
WORKERS ?= 2

.PHONY: setup demo test bench data lint colcon clean

setup:
	bash scripts/setup.sh

demo: setup
	$(VENV)/bin/build_scene --items $(DEMO_ITEMS) --seed 0 --out $(OUT)
	@echo "demo output: $(OUT)/scene.npz $(OUT)/scene.ply $(OUT)/topview.png"

test: setup
	$(PY) -m pytest tests

bench: setup
	$(PY) scripts/bench_foundation.py
	$(PY) scripts/bench_datagen.py

data: setup
	$(VENV)/bin/generate_data --labels semantic --scenes $(DATA_SCENES) --trials 16 --workers $(WORKERS) --out data/semantic
	$(VENV)/bin/generate_data --labels stability --scenes $(DATA_SCENES) --trials 16 --workers $(WORKERS) --out data/stability
	$(VENV)/bin/dataset_stats data/semantic
	$(VENV)/bin/dataset_stats data/stability

lint: setup
	$(VENV)/bin/ruff check packages tests scripts
	$(VENV)/bin/ruff format --check packages tests scripts

colcon: setup
	$(VENV)/bin/colcon build --base-paths packages

clean:
	rm -rf build install log out .pytest_cache

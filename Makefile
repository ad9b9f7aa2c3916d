# Packing cell: `make demo` runs the main job, `make test` the test suite; both set the machine up first.
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out/demo
# The order: the thesis's (section 3.6), from packages/pack_cell/pack_cell/config/cell.yaml, unless
# DEMO_ITEMS=apple,lemon,... is given.
DEMO_ITEMS ?=

# Training data: a variety dataset (item variants whose look is independent of their class, order
# prefixes, drops aimed where the rule can accept them), 16 trials a scene, 2 workers, and a second
# round with more empty boxes and corner-edge drops. Both models train on the two as one: the
# developed model on their semantic labels, the baseline relabelled by stability.
DATA_SCENES ?= 4000
WORKERS ?= 2
DATA ?= data/variety
DATA_R3 ?= $(DATA)_r3

# Trained models: out/train/<name>; `make ship` copies the best checkpoints into the package.
TRAIN_OUT ?= out/train
CHECKPOINTS := packages/pack_affordance/pack_affordance/checkpoints

.PHONY: setup demo test bench data train ship validate eval eval-quick lint colcon clean

setup:
	bash scripts/setup.sh

# The cell's nodes (sim, affordance, packer) as separate processes pack the order over DDS; the
# order's 3D view (a Rerun recording) goes beside its report, and pack_cell prints how to open it.
demo: setup
	$(VENV)/bin/pack_cell $(if $(DEMO_ITEMS),--order $(DEMO_ITEMS)) --order-id thesis_order --report-dir $(OUT) --view-recording
	@echo "demo report: $(OUT)/thesis_order/report.md (node logs: $(OUT)/logs)"

test: setup
	$(PY) -m pytest tests --durations=20

bench: setup
	$(PY) scripts/bench_foundation.py
	$(PY) scripts/bench_datagen.py
	$(PY) scripts/bench_affordance.py
	$(PY) scripts/bench_cell.py

data: setup
	$(VENV)/bin/generate_data --labels semantic --variety --order-fraction 0.3 --proposal-fraction 0.5 --scenes $(DATA_SCENES) --trials 16 --workers $(WORKERS) --out $(DATA)
	$(VENV)/bin/generate_data --labels semantic --variety --empty-fraction 0.3 --order-fraction 0.3 --proposal-fraction 0.6 --scenes $$(( $(DATA_SCENES) / 2 )) --trials 16 --workers $(WORKERS) --seed 2 --out $(DATA_R3)
	$(VENV)/bin/dataset_stats $(DATA)
	$(VENV)/bin/dataset_stats $(DATA_R3)

train: setup
	$(VENV)/bin/train_affordance $(DATA) $(DATA_R3) --config packages/pack_affordance/config/developed.yaml --out $(TRAIN_OUT)/developed --resume
	$(VENV)/bin/train_affordance $(DATA) $(DATA_R3) --labels stability --config packages/pack_affordance/config/baseline.yaml --out $(TRAIN_OUT)/baseline --resume

ship:
	cp $(TRAIN_OUT)/developed/best.pt $(CHECKPOINTS)/developed.pt
	cp $(TRAIN_OUT)/baseline/best.pt $(CHECKPOINTS)/baseline.pt

validate: setup
	$(VENV)/bin/validate_affordance $(DATA) --checkpoint developed
	$(VENV)/bin/validate_affordance $(DATA) --checkpoint baseline

# The evaluation suite (thesis chapter 3 + success rates): report.md, results.json, figures/.
EVAL_OUT ?= out/eval
eval: setup
	$(VENV)/bin/evaluate_affordance all --out $(EVAL_OUT)

eval-quick: setup
	$(VENV)/bin/evaluate_affordance all --quick --out $(EVAL_OUT)_quick

lint: setup
	$(VENV)/bin/ruff check packages tests scripts
	$(VENV)/bin/ruff format --check packages tests scripts

# pack_interfaces against the venv's ROS 2 wheels needs their include-folder fix-up (not in a ROS install).
colcon: setup
	AMENT_PREFIX_PATH=$(abspath $(VENV)) $(VENV)/bin/colcon build --base-paths packages \
	  --cmake-args -DCMAKE_PROJECT_INCLUDE=$(CURDIR)/scripts/interfaces/wheel_prefix_fixes.cmake \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) -DBUILD_TESTING=OFF

clean:
	rm -rf build install log out .pytest_cache

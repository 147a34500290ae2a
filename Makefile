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
# Keep numpy's BLAS from spinning beside torch's threads (docs/design.md, "Speed facts").
export OPENBLAS_NUM_THREADS ?= 1

DATA ?= data
MODEL ?= models/msx-fast-sim
TRAIN_SIZE ?= 256

.PHONY: help venv test test-all demo clean bench data masks model endnet model-wide eval eval-shift rank servo-eval servo-rec model-servo options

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

JOBS ?= 2
data: $(DATA)/sim-train/manifest.yaml ## Render the training videos of datasets/sim-train.yaml (resumable; JOBS=N worker processes)
$(DATA)/%/manifest.yaml: datasets/%.yaml | $(STAMP)
	$(MSX) simulate dataset --recipe $< --out $(DATA)/$* --jobs $(JOBS)

masks: $(DATA)/sim-train-$(TRAIN_SIZE).h5 ## Build the training set (dataset.h5) from the rendered labels
$(DATA)/sim-train-$(TRAIN_SIZE).h5: $(DATA)/sim-train/manifest.yaml
	$(MSX) build-masks $(DATA)/sim-train/*.labels.h5 --out $@ --size $(TRAIN_SIZE) --fps 0 --preview 8

# The shipped model's recipe, in three stages of one run (each resumes the last checkpoint):
# 1. the paper's loss (dice + bits BCE), Adam at 1e-3, fp32;
# 2. + a per-pixel BCE on the mask, bf16 autocast (AMX), same lr;
# 3. lr 3e-4 to settle.
MODEL_STEPS_1 ?= 5600
MODEL_STEPS_2 ?= 13827
MODEL_STEPS_3 ?= 15300
TRAIN_ARGS = --preset fast --folds 5 --fold 0 --epochs 40 --optimizer adam --threads 2 --seed 0 --name $(notdir $(MODEL))
model: $(MODEL)/model.yaml ## Train the shipped default model (3 stages, fold 0 of 5 held out; seeds fixed; ~2.5 h on 2 cores)
$(MODEL)/model.yaml: $(DATA)/sim-train-$(TRAIN_SIZE).h5
	$(MSX) train $< --out $(MODEL) $(TRAIN_ARGS) --lr 1e-3 --max-steps $(MODEL_STEPS_1)
	$(MSX) train $< --out $(MODEL) $(TRAIN_ARGS) --lr 1e-3 --max-steps $(MODEL_STEPS_2) --resume --amp --mask-bce-weight 1
	$(MSX) train $< --out $(MODEL) $(TRAIN_ARGS) --lr 3e-4 --max-steps $(MODEL_STEPS_3) --resume --amp --mask-bce-weight 1

# The tip/tail network shipped in the package (magsuture.localize.rescue.polarity): patches at the labelled ends
# of the training videos only (never an eval or held-out clip), 3,000 Adam steps, seeds fixed.
ENDNET := lib/magsuture/data/endnet.npz
endnet: $(DATA)/sim-train/manifest.yaml ## Train the tip/tail network shipped in the package (~6 min on one core)
	$(BIN)/python scripts/train_endnet.py $(ENDNET) $(DATA)/sim-train/*.labels.h5 --steps 3000 --seed 0

# An experiment, not the shipped model (README, Results): the shipped model fine-tuned on
# sim-train plus 800 one-second scenes (datasets/sim-train-wide.yaml), its held-out videos kept
# held out (datasets/finetune-wide.yaml): 4. lr 3e-4, fresh Adam; 5. lr 1e-4 to settle.
WIDE := $(DATA)/runs/$(notdir $(MODEL))-wide
TUNE_ARGS = --preset fast --config datasets/finetune-wide.yaml --epochs 40 --optimizer adam --threads 2 --seed 0 --name $(notdir $(WIDE)) --amp --mask-bce-weight 1
$(DATA)/sim-train-all-$(TRAIN_SIZE).h5: $(DATA)/sim-train/manifest.yaml $(DATA)/sim-train-wide/manifest.yaml
	$(MSX) build-masks $(DATA)/sim-train/*.labels.h5 $(DATA)/sim-train-wide/*.labels.h5 --out $@ --size $(TRAIN_SIZE) --fps 0 --preview 8
model-wide: $(WIDE)/model.yaml ## Experiment: fine-tune the shipped model on 800 more rendered scenes (~1.5 h on 2 cores)
$(WIDE)/model.yaml: $(DATA)/sim-train-all-$(TRAIN_SIZE).h5 datasets/finetune-wide.yaml
	$(MSX) train $< --out $(WIDE) $(TUNE_ARGS) --lr 3e-4 --max-steps 8000 --init-from $(MODEL)
	$(MSX) train $< --out $(WIDE) $(TUNE_ARGS) --lr 1e-4 --max-steps 10000 --resume

eval: $(STAMP) ## Localize fresh clips of every category (datasets/sim-eval.yaml) and score them the paper's way
	$(MSX) simulate dataset --recipe datasets/sim-eval.yaml --out $(DATA)/sim-eval
	$(MSX) localize-video $(DATA)/sim-eval/*.mp4 --model $(MODEL) --out-dir $(OUT)/eval/poses
	$(MSX) eval $(OUT)/eval/poses/*.poses.h5 --labels $(DATA)/sim-eval/*.labels.h5 --out $(OUT)/eval/report

# The held-out look (README, Results): eval's steps on datasets/sim-shift.yaml, whose appearance lies outside
# every training range. SHIFT_DISH=truth (default) gives each clip its true dish (from its labels, as the
# independent check of another renderer's scenes did), so the score is the localizer's alone: on this look
# the automatic dish calibration fails outright on some clips, which would stop the run. SHIFT_DISH=auto
# calibrates automatically, as eval does.
SHIFT_DISH ?= truth
eval-shift: $(STAMP) ## As eval, on a held-out look never trained on (datasets/sim-shift.yaml); the true dish unless SHIFT_DISH=auto
	$(MSX) simulate dataset --recipe datasets/sim-shift.yaml --out $(DATA)/sim-shift
	if [ "$(SHIFT_DISH)" = truth ]; then $(BIN)/python scripts/true_dish.py $(DATA)/sim-shift; \
	else rm -f $(DATA)/sim-shift/*.dish.yaml $(DATA)/sim-shift/*.dish.png; fi
	$(MSX) localize-video $(DATA)/sim-shift/*.mp4 --model $(MODEL) --out-dir $(OUT)/eval-shift/poses
	$(MSX) eval $(OUT)/eval-shift/poses/*.poses.h5 --labels $(DATA)/sim-shift/*.labels.h5 --out $(OUT)/eval-shift/report

# The measuring stick for two models (docs/localizer.md, "Is one model better than another?"): MODEL on 160
# short clips of each look (datasets/sim-rank.yaml, sim-rank-shift.yaml; each clip given its true dish),
# a report per look in $(OUT)/rank/<model>/. Then `msx eval $(OUT)/rank/B/shift --compare $(OUT)/rank/A/shift`
# says, per category, whether B beats A beyond clip-to-clip chance.
RANK_OUT = $(OUT)/rank/$(notdir $(MODEL))
rank: $(STAMP) ## Score MODEL on 2 x 160 short clips (training and held-out look), to compare models with msx eval --compare
	$(MSX) simulate dataset --recipe datasets/sim-rank.yaml --out $(DATA)/sim-rank
	$(MSX) simulate dataset --recipe datasets/sim-rank-shift.yaml --out $(DATA)/sim-rank-shift
	$(BIN)/python scripts/true_dish.py $(DATA)/sim-rank $(DATA)/sim-rank-shift
	$(MSX) localize-video $(DATA)/sim-rank/*.mp4 --model $(MODEL) --out-dir $(RANK_OUT)/train-look/poses
	$(MSX) eval $(RANK_OUT)/train-look/poses/*.poses.h5 --labels $(DATA)/sim-rank/*.labels.h5 --out $(RANK_OUT)/train-look --no-plots
	$(MSX) localize-video $(DATA)/sim-rank-shift/*.mp4 --model $(MODEL) --out-dir $(RANK_OUT)/shift/poses
	$(MSX) eval $(RANK_OUT)/shift/poses/*.poses.h5 --labels $(DATA)/sim-rank-shift/*.labels.h5 --out $(RANK_OUT)/shift --no-plots

SERVO_SEEDS ?= 1 2 3
SERVO_RUN = $(MSX) servo --sim --path $(OUT)/servo/running.yaml

# The paper's path: three passes through a 5 mm band at 0.2 mm/s.
$(OUT)/servo/running.yaml: | $(STAMP)
	mkdir -p $(OUT)/servo
	$(MSX) plan-path running --tissue-center 0 0 --tissue-angle 90 --passes 3 --bite 3 --spacing 5 --speed 0.2 \
	  --out $@ --preview $(OUT)/servo/running.png

servo-eval: $(STAMP) $(OUT)/servo/running.yaml ## The paper's running-suture experiment in simulation: A-D x SERVO_SEEDS scenes, network and ideal localizer
	@# The network runs (every tick rendered and localized, about 5 min each on 2 cores), JOBS at a time;
	@# a run the supervisor stops is a result, not a failure of the target.
	for s in $(SERVO_SEEDS); do for c in A B C D; do echo "$$c $$s"; done; done | xargs -P $(JOBS) -L 1 sh -c \
	  '$(SERVO_RUN) --category $$0 --seed $$1 --localizer network --model $(MODEL) --threads 1 --log $(OUT)/servo/network_$$0_s$$1.h5 \
	   > $(OUT)/servo/network_$$0_s$$1.txt 2>&1 || true'
	@# The ideal localizer reads no image: the category does not matter, one run per seed.
	for s in $(SERVO_SEEDS); do \
	  $(SERVO_RUN) --seed $$s --localizer truth --log $(OUT)/servo/truth_s$$s.h5 || true; \
	  $(SERVO_RUN) --seed $$s --localizer truth --config configs/paper-law.yaml --log $(OUT)/servo/paperlaw_s$$s.h5 || true; \
	done
	$(MSX) eval $(OUT)/servo/network_*.h5 --out $(OUT)/servo/report_network
	$(MSX) eval $(OUT)/servo/truth_*.h5 --out $(OUT)/servo/report_truth
	$(MSX) eval $(OUT)/servo/paperlaw_*.h5 --out $(OUT)/servo/report_paperlaw

# An experiment, not the shipped model (README, Control): the shipped model fine-tuned on sim-train plus
# the servo's own scenes at other seeds than servo-eval's: ideal-localizer runs of the running suture,
# recorded at 2 frames/s (10 Hz loop, one frame in 5) with their exact labels.
SERVO_REC_SEEDS ?= 100 101 102 103
SERVO_TUNED := $(DATA)/runs/$(notdir $(MODEL))-servo
servo-rec: $(STAMP) $(OUT)/servo/running.yaml ## Record labelled servo runs for the servo fine-tuning experiment (JOBS at a time)
	mkdir -p $(DATA)/servo-rec
	for s in $(SERVO_REC_SEEDS); do for c in A B C D; do echo "$$c $$s"; done; done | xargs -P $(JOBS) -L 1 sh -c \
	  'test -f $(DATA)/servo-rec/servo_$$0_s$$1.labels.h5 || $(MSX) servo --sim --path $(OUT)/servo/running.yaml --category $$0 --seed $$1 \
	   --localizer truth --set loop.rate_hz=10 --record-video $(DATA)/servo-rec/servo_$$0_s$$1.mp4 --record-every 5 \
	   --log $(DATA)/servo-rec/servo_$$0_s$$1.h5 > $(DATA)/servo-rec/servo_$$0_s$$1.txt 2>&1'
$(DATA)/sim-train-servo-$(TRAIN_SIZE).h5: $(DATA)/sim-train/manifest.yaml
	$(MAKE) servo-rec
	$(MSX) build-masks $(DATA)/sim-train/*.labels.h5 $(DATA)/servo-rec/*.labels.h5 --out $@ --size $(TRAIN_SIZE) --fps 0 --preview 8
model-servo: $(SERVO_TUNED)/model.yaml ## Experiment: fine-tune the shipped model on the servo's own scenes (~15 min on 2 cores)
$(SERVO_TUNED)/model.yaml: $(DATA)/sim-train-servo-$(TRAIN_SIZE).h5 datasets/finetune-servo.yaml
	$(MSX) train $< --out $(SERVO_TUNED) --preset fast --config datasets/finetune-servo.yaml --epochs 40 --optimizer adam \
	  --threads 2 --seed 0 --name $(notdir $(SERVO_TUNED)) --amp --mask-bce-weight 1 --lr 3e-4 --max-steps 1500 --init-from $(MODEL)

bench: $(STAMP) ## Measure speed and memory (see BENCHMARKS.md for the recorded results)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/run.py --model $(MODEL) --out $(OUT)/bench

options: $(STAMP) ## Regenerate docs/options.md from the configuration classes' docstrings
	$(BIN)/python scripts/options_doc.py

clean: ## Remove generated outputs (not the venv)
	rm -rf $(OUT)

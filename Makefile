# LatentGust — every stage from one place. Each target sets up the virtual env itself.
PY       ?= python3
VENV     ?= .venv
BIN      := $(VENV)/bin
STAMP    := $(VENV)/.installed
export OMP_NUM_THREADS ?= 1
export PIP_CACHE_DIR ?= $(HOME)/.cache/pip

.PHONY: setup run fmus precursor figures test test-slow bench bench-pyshred data data-fixed train train-fixed calibrate lint clean

#: the shipped model `make run` co-simulates with (`make train` writes it)
MODEL    ?= models/latentgust-cpu-v3
# kept in the shipped model's card (`note`): what changed against the model it replaces
TRAIN_NOTE = v3: POD-DL-ROM decoder family (150 POD modes of the train split, MLPs to and from the latent), windows of 25 snapshots per step, cosine learning rate; replaces the conv decoder of latentgust-cpu-v2 (decoder floor 0.509 on the test split)

setup: $(STAMP)

# torch is pinned first so pip takes the CPU wheel on disk instead of a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "torch==2.13.0"
	$(BIN)/pip install -q -e ".[dev,distributed]"
	touch $(STAMP)

# The two FMUs (FMI 2 co-simulation, linux64) into build/; the estimator bundles $(MODEL) when it exists.
fmus: setup
	$(BIN)/python -m orchestration.fmubuild --out build $(if $(wildcard $(MODEL)/card.json),--model $(MODEL))

# The steady precursor states shipped for the shipped model's case (solver_fmu/resources/precursor/,
# so a first `make run` does not march them): rewrite them after a change of the solver's physics.
precursor: setup
	$(BIN)/python -m orchestration.precursor --model $(MODEL)

# Live co-simulation of the paper's Fig. 5 case (solver FMU → sensors → estimator FMU), recorded to
# results/run.mcap, run.png, run.nc. Without the shipped model it stops before building anything.
run: setup
	@test -f $(MODEL)/card.json || { echo "make run: no trained model at $(MODEL)/ (card.json + weights.safetensors)." \
	  "Train it first (make data; make train), or run 'make run MODEL=path/to/model'. No stand-in model is used." >&2; exit 2; }
	$(MAKE) fmus
	$(BIN)/latentgust cosim --model $(MODEL) --fmus build --out results/run

# The paper's experiments and the test-split metrics (docs/journal/2026-12-15-experiments.md) into
# results/experiments/; cached: rerun to resume. Needs the shipped model and `make data`;
# the shadow study also `make data-fixed` and `make train-fixed` (until then it says so and the target fails).
figures: setup
	@test -f $(MODEL)/card.json || { echo "make figures: no trained model at $(MODEL)/: run 'make train' first," \
	  "or 'make figures MODEL=path/to/model'." >&2; exit 2; }
	$(MAKE) fmus
	$(BIN)/latentgust experiments all --model $(MODEL) --fmus build --out results/experiments

test: setup
	$(BIN)/pytest -q -m "not slow" --timeout=1200

test-slow: setup
	$(BIN)/pytest -q -m slow --timeout=3000

bench: setup
	$(BIN)/python -m bench.run --out results/bench.json

# optional: the PySHRED reference of issue 24 (its own venv .venv-pyshred: pyshred needs numpy < 2)
bench-pyshred: setup
	bash bench/pyshred_reference.sh

data: setup
	$(BIN)/latentgust dataset --preset paper --out data/paper

data-fixed: setup
	$(BIN)/latentgust dataset --preset fixed-alpha --out data/fixed-alpha

# the shipped default model (the POD config cpu-v3, ≤ 2 h on 2 cores); rerun the same target to resume;
# then the card's calibration, in the order the shipped card got it
train: setup
	OMP_NUM_THREADS=2 $(BIN)/latentgust train --data data/paper --config cpu-v3 --out models/latentgust-cpu-v3 \
	  --note "$(TRAIN_NOTE)"
	$(MAKE) calibrate CAL_MODEL=models/latentgust-cpu-v3

# the card's filter calibration (docs/journal/2026-12-15-estimator-verification.md): the isotropic Q,
# the loads' predictive error (the filter residual on validation seeds 0-1), the recovery catalogue
CAL_MODEL ?= $(MODEL)
calibrate: setup
	$(BIN)/python -m training.train.calibration --model $(CAL_MODEL) --isotropic-q --write
	$(BIN)/python -m orchestration.experiments.libeval --model $(CAL_MODEL) --data data/paper --split validation \
	  --seeds 0 1 --set predictive_error=false --set innovation_gate=1000 --set recovery_ratio=0.0 \
	  --json $(CAL_MODEL)/.calibration-libeval.json
	$(BIN)/python -m training.train.calibration --model $(CAL_MODEL) --from-metrics \
	  --from-libeval $(CAL_MODEL)/.calibration-libeval.json --write
	rm -f $(CAL_MODEL)/.calibration-libeval.json
	$(BIN)/python -m training.train.calibration --model $(CAL_MODEL) --data data/paper --catalogue 2 --write

train-fixed: setup
	OMP_NUM_THREADS=2 $(BIN)/latentgust train --data data/fixed-alpha --config fixed-alpha --out models/latentgust-fixed-alpha-v1

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) results build .pytest_cache

# Training / export of the Gated2Depth generator (models/). The runtime never needs torch:
# `setup-train` adds it (from PyPI, with its CUDA libraries, ~3 GB, ~70 s here) on top of `setup`.
.PHONY: setup-train model model-ship model-import test-models bench-models

TRAIN_STAMP := $(VENV)/.setup-train-done
MODEL_WORK ?= $(CACHE)/model
TRAIN_ENV := PYTHONPATH=$(ROOT)/models

setup-train: $(TRAIN_STAMP) ## install torch and the training deps into .venv

$(TRAIN_STAMP): models/requirements-train.lock $(SETUP_STAMP)
	$(PY) -m pip install -q -r models/requirements-train.lock
	touch $@

model: setup-train ## retrain and re-export the shipped real-time INT8 model (short CPU schedule, ~2 h on 2 cores)
	$(TRAIN_ENV) nice -n 5 $(PY) -m gatedepth_train.make_model --work $(MODEL_WORK)

model-ship: setup-train ## re-export, quantise, evaluate and write the model cards from existing runs
	$(TRAIN_ENV) nice -n 5 $(PY) -m gatedepth_train.make_model --work $(MODEL_WORK) --steps ship

test-models: setup-train ## training/export tests that need torch (one tiny training step, ONNX/INT8 round trip)
	$(TRAIN_ENV) $(PY) -m pytest -q tests/unit/test_model_train.py

bench-models: setup-train ## the shipped generators in onnxruntime INT8 against torch eager FP32 (same frames)
	$(TRAIN_ENV) $(PY) -m gatedepth_train.bench_eager --out $(ROOT)/out/bench

model-import: setup-train ## ship runs trained elsewhere (models/gpu_train.sh): make model-import BUNDLE=<its folder>
	@test -n "$(BUNDLE)" || { echo "model-import: name the folder: make model-import BUNDLE=DIR" >&2; exit 2; }
	$(TRAIN_ENV) nice -n 5 $(PY) -m gatedepth_train.run_bundle unpack $(BUNDLE) --work $(MODEL_WORK) --ship

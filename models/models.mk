# training / export rules (owned by the model work). Placeholder until it lands.
.PHONY: setup-train model
setup-train: setup ## install torch and the training deps into .venv
model: setup-train ## retrain and re-export the shipped INT8 models

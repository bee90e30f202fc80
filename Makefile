# qrl-study: `make help` lists the targets. Every target builds .venv from environment.lock first when missing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= paper
SCHEDULER ?=
DEVICE ?= cpu
NOTEBOOK ?=
STUDY_ARGS := $(if $(SCHEDULER),--scheduler $(SCHEDULER)) --device $(DEVICE)

.DEFAULT_GOAL := help
.PHONY: help setup lock test bench validate reproduce plan run lab clean

help:  ## list the targets
	@grep -E '^[a-z]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 12

$(VENV)/.done: environment.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r environment.lock
	$(VENV)/bin/pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $@

setup: $(VENV)/.done  ## build .venv from environment.lock (no hand steps)

lock:  ## re-resolve requirements.in into environment.lock
	rm -rf .lockenv && $(PYTHON) -m venv .lockenv
	.lockenv/bin/pip install --quiet --upgrade pip && .lockenv/bin/pip install --quiet -r requirements.in
	{ sed -n '1,3p' environment.lock; .lockenv/bin/pip freeze | grep -v '^-e'; } > environment.lock.new
	mv environment.lock.new environment.lock && rm -rf .lockenv

test: setup  ## run the test suite (what CI runs)
	$(PY) -m pytest

bench: setup  ## speed benchmarks against PennyLane; writes benchmarks/results.json
	$(PY) -m benchmarks

validate: setup  ## learning check: 10 agents, Fig. 4 CartPole re-uploading model, 300 episodes
	$(PY) -m study validate

plan: setup  ## runs, agent-steps and estimated wall time of every notebook for PROFILE
	@for f in params/*.yaml; do $(PY) -m study plan $$f --profile $(PROFILE); done

run: setup  ## run one sweep: make run NOTEBOOK=scaling_ablation PROFILE=quick
	$(PY) -m study run params/$(NOTEBOOK).yaml --profile $(PROFILE) $(STUDY_ARGS)

reproduce: setup  ## execute every notebook headless into reports/PROFILE/ with summary.md
	$(PY) -m study reproduce --profile $(PROFILE) $(STUDY_ARGS)

lab: setup  ## start JupyterLab on the notebooks
	$(VENV)/bin/jupyter lab notebooks/

clean:  ## remove reports and figures (keeps the results store)
	rm -rf reports figures

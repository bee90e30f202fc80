# qrl-study: `make help` lists the targets and variables. Every target but help, lock and clean builds .venv
# from environment.lock first when missing. Override a variable on the command line:
# make reproduce PROFILE=quick NOTEBOOK=supervised
ROOT := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
ifneq ($(abspath $(CURDIR)),$(ROOT))
# make -f path/to/Makefile from another folder: the same targets and variables, run from the checkout root
GOALS := $(or $(MAKECMDGOALS),help)
.PHONY: $(GOALS)
$(firstword $(GOALS)):
	@$(MAKE) --no-print-directory -C '$(ROOT)' -f Makefile $(MAKECMDGOALS)
ifneq ($(words $(GOALS)),1)
$(wordlist 2,$(words $(GOALS)),$(GOALS)):
	@:
endif
else
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= paper
SCHEDULER ?=
DEVICE ?= cpu
NOTEBOOK ?=
REPORTS ?= reports
SET ?=
WORKERS ?=
STUDY_ARGS := $(if $(SCHEDULER),--scheduler $(SCHEDULER)) --device $(DEVICE)
WORKERS_ARGS := $(if $(WORKERS),--workers $(WORKERS))
# what plan, run and compare print first: the settings they apply
SAYS = @echo 'make $@: PROFILE=$(PROFILE), overrides: $(or $(SET),none)$(if $(WORKERS),; WORKERS=$(WORKERS))'
# JupyterLab refuses to start as root (a container's default) without --allow-root
LAB_ARGS = $(if $(filter 0,$(shell id -u 2>/dev/null)),--allow-root)
NOTEBOOK_ARGS := $(foreach n,$(NOTEBOOK),--notebook $(n))
SET_ARGS := $(if $(SET),--set '$(SET)')
# the sweep files of NOTEBOOK (default: all); a misspelt name stops with one line naming the choices
SWEEPS = $(foreach n,$(or $(NOTEBOOK),$(basename $(notdir $(wildcard params/*.yaml)))),$(if $(wildcard params/$(n).yaml),params/$(n).yaml,$(error NOTEBOOK=$(n): no such notebook; choose from $(basename $(notdir $(wildcard params/*.yaml))))))

.DEFAULT_GOAL := help
.PHONY: sync help setup lock test lint bench gpu-check validate verify reproduce report digests plan run compare ls lab clean

help:  ## list the targets and variables
	@echo "targets:"
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 12 | sed 's/^/  /'
	@echo "variables (make TARGET VAR=value):"
	@echo "  PYTHON     interpreter that builds .venv (now: $(PYTHON); needs Python >= 3.11)"
	@echo "  PROFILE    sweep profile: paper (the paper's settings, hours), quick (minutes), smoke (seconds); now: $(PROFILE)"
	@echo "  NOTEBOOK   reproduce/run/plan/ls only these notebooks, space separated (now: $(or $(NOTEBOOK),all))"
	@echo "  SET        config overrides for run/reproduce/plan/ls/compare/verify, e.g. SET=\"lr.variational=0.01 agents=5\" (now: $(or $(SET),none))"
	@echo "  DEVICE     cpu, cuda or auto (CUDA for the runs it measures faster; now: $(DEVICE))"
	@echo "  SCHEDULER  Dask scheduler address such as tcp://127.0.0.1:8786 (now: $(or $(SCHEDULER),local processes))"
	@echo "  WORKERS    local worker processes for plan/run/compare (now: $(or $(WORKERS),every core); run/compare: 0 runs in make's process)"
	@echo "  REPORTS    where reproduce writes PROFILE/ (now: $(REPORTS); reports/paper/ holds the committed reference)"

$(VENV)/.done: environment.lock pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; install Python 3.11 or name one: make setup PYTHON=/path/to/python3.11" >&2; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "make: $(PYTHON) is older than Python 3.11; name another: make setup PYTHON=python3.12" >&2; exit 1; }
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
	{ sed -n '1,3p' environment.lock; .lockenv/bin/pip freeze | grep -v '^-e' | sed -E 's/\+[A-Za-z0-9.]+$$//'; } > environment.lock.new
	mv environment.lock.new environment.lock && rm -rf .lockenv

test: setup  ## run the test suite (what CI runs)
	$(PY) -m pytest -n auto --dist loadfile  # one test file per core: module fixtures run once

lint: setup  ## ruff check of src/, tests/ and benchmarks/, and the import layers (both set in pyproject.toml)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/lint-imports

bench: setup  ## speed benchmarks against PennyLane and the CLI start-up; writes the untracked benchmarks/latest.json (python -m benchmarks --record: results.json)
	$(PY) -m benchmarks

gpu-check: setup  ## on a CUDA machine: the CUDA tests, then CPU against CUDA into benchmarks/results.json (a few minutes)
	$(PY) -c 'import sys, torch; sys.exit(not torch.cuda.is_available())' || { echo "make gpu-check: torch sees no CUDA here" >&2; exit 1; }
	$(PY) -m pytest tests/trainers/test_cuda.py tests/numerics/test_models.py -k cuda
	$(PY) -m benchmarks gpu --record

validate: setup  ## learning check: 10 agents, Fig. 3 CartPole re-uploading model, 300 episodes
	$(PY) -m study validate

verify: setup  ## retrain the first episodes of a sample of reference runs and compare with their digests (~3.5 min; SET="arithmetic=fast": statistically)
	$(PY) -m study verify $(SET_ARGS)

plan: setup  ## runs, agent-steps and estimated wall time of every notebook (or NOTEBOOK=...) for PROFILE and SET
	$(SAYS)
	@for f in $(SWEEPS); do $(PY) -m study plan $$f --profile $(PROFILE) $(WORKERS_ARGS) $(SET_ARGS) || exit $$?; done

run: setup  ## run one sweep: make run NOTEBOOK=scaling_ablation PROFILE=quick [SET="lr.variational=0.01"]
	@test -n "$(NOTEBOOK)" || { echo "make run: name the sweep, e.g. make run NOTEBOOK=scaling_ablation PROFILE=quick" >&2; exit 2; }
	$(SAYS)
	@for f in $(SWEEPS); do $(PY) -m study run $$f --profile $(PROFILE) $(STUDY_ARGS) $(WORKERS_ARGS) $(SET_ARGS) || exit $$?; done

compare: setup  ## run NOTEBOOK (what is missing) and draw it against the reference: reports/compare/NOTEBOOK-PROFILE-SET/
	@test -n "$(NOTEBOOK)" || { echo "make compare: name the notebook, e.g. make compare NOTEBOOK=target_period PROFILE=quick SET=\"lr.variational=0.01\"" >&2; exit 2; }
	$(SAYS)
	@for f in $(SWEEPS); do $(PY) -m study compare $$f --profile $(PROFILE) $(STUDY_ARGS) $(WORKERS_ARGS) $(SET_ARGS) || exit $$?; done

reproduce: setup  ## execute the notebooks (all, or NOTEBOOK=...) headless into REPORTS/PROFILE/ with summary.md
	$(PY) -m study reproduce --profile $(PROFILE) --reports $(REPORTS) $(STUDY_ARGS) $(NOTEBOOK_ARGS) $(SET_ARGS)

report: setup  ## redraw reports/PROFILE/ from its committed digests in about 5 minutes on 2 cores, no training
	$(PY) -m study report --profile $(PROFILE) $(NOTEBOOK_ARGS)

digests: setup  ## write the digests of PROFILE's stored runs (results/) into reports/PROFILE/digests/, then report
	$(PY) -m study report --profile $(PROFILE) --export results $(NOTEBOOK_ARGS)

ls: setup  ## what the results store holds and lacks for PROFILE (every sweep, or NOTEBOOK=...)
	$(PY) -m study ls $(if $(NOTEBOOK),$(SWEEPS)) --profile $(PROFILE) $(SET_ARGS)

lab: setup  ## start JupyterLab on the notebooks
	$(VENV)/bin/jupyter lab notebooks/ $(LAB_ARGS)

sync: setup  ## bring each notebook and its .py twin (Jupytext percent format) in line, the newer one winning
	$(VENV)/bin/jupytext --sync notebooks/*.ipynb

clean:  ## remove figures/ and every report but the committed reports/paper/ (keeps the results store)
	rm -rf figures
	[ ! -d reports ] || find reports -mindepth 1 -maxdepth 1 ! -name paper -exec rm -rf {} +
endif

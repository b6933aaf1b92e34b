# Two commands do all set-up on a fresh machine: `make serve` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install serve test lint format guide bench fidelity reproduce-small clean docker-check

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The server listens at once; it compiles the numba kernels in the background (GET /api/warmup, README "Cold start").
serve: $(STAMP) guide
	$(BIN)/lanechange serve

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The user guide (docs/guide/, mkdocs --strict) into static/guide/, which `lanechange serve` serves at /guide/.
guide: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --quiet --strict -f docs/mkdocs.yml

test: $(STAMP) lint guide
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/lanechange bench sim --json

# `make fidelity`: the six planners against the paper's Scenario 2 curve (30 points at 300 episodes, 1000
# iterations: 9,000 episodes, about 2 hours on 2 cores; resumable).  FIDELITY_FLAGS="--points quick": λ in {1, 4}.
FIDELITY_FLAGS ?=
fidelity: $(STAMP)
	$(BIN)/lanechange fidelity $(FIDELITY_FLAGS)

# `make reproduce-small`: the four SPEC §8 studies at a small episode count (about 35 minutes on 2 cores), then the
# report (plots, cells.csv, summary.md) in $(SMALL_OUT). Re-running it resumes an interrupted sweep.
SMALL_EPISODES ?= 60
SMALL_ITERATIONS ?= 300
SMALL_DB ?= data/reproduce-small.sqlite
SMALL_OUT ?= docs/guide/reproduce-small
SMALL_FLAGS = --episodes $(SMALL_EPISODES) --iterations $(SMALL_ITERATIONS) --db $(SMALL_DB)

reproduce-small: $(STAMP)
	$(BIN)/lanechange sweep --study pareto $(SMALL_FLAGS)
	$(BIN)/lanechange sweep --study correlation $(SMALL_FLAGS)
	$(BIN)/lanechange sweep --study correlation-robustness $(SMALL_FLAGS)
	$(BIN)/lanechange sweep --study domain-robustness $(SMALL_FLAGS)
	$(BIN)/lanechange report --all --db $(SMALL_DB) --out $(SMALL_OUT)

clean:
	rm -rf $(VENV) build *.egg-info static/guide

# `make docker-check`: build the image with docker or podman and check it end to end (scripts/docker_check.py; one
# JSON summary). Not part of `make test`: it needs a container engine and the base image.
docker-check:
	$(PY) scripts/docker_check.py

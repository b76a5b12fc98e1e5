# asv-twin: every target creates and uses .venv itself.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
STAMP  := $(VENV)/.installed
OUT    ?= runs/demo

.PHONY: setup lint test test-fast demo episodes bench profile results clean

setup: $(STAMP)

# torch first: the pinned CPU build lies on this machine's disk; a bare `torch` pulls CUDA.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install torch==2.13.0
	$(PIP) install -e '.[dev]'
	touch $(STAMP)

# ruff (lint, format) over everything; mypy: strict on twin_core, checked on service and clients
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# every tier: twin_core, service, clients (unit) and e2e (real servers, browser, faults, load, Ray),
# on two pytest workers, a test file per worker at a time (its module fixtures made once): most of
# the e2e tier waits on servers and streams, which leaves a core for the other file
test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile tests

# the unit tiers, for the edit loop (two workers too: 1m22s against 1m58s on one, on 2 cores)
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 -m "not slow" tests/twin_core tests/service tests/clients tests/test_architecture.py

demo: $(STAMP)
	$(VENV)/bin/asv-twin demo --data-dir data

# one closed-loop episode per scenario, without the service
episodes: $(STAMP)
	$(VENV)/bin/asv-twin simulate --scenario crossing_give_way --seed 1 --disturbances light --out $(OUT)/crossing_give_way
	$(VENV)/bin/asv-twin simulate --scenario random --seed 7 --disturbances light --out $(OUT)/random_7

bench: $(STAMP)
	$(VENV)/bin/asv-twin bench nmpc
	$(PY) benchmarks/baseline_seeds.py --seeds 20
	$(PY) benchmarks/train_speed.py --mode weights
	$(PY) benchmarks/train_speed.py --mode model
	$(PY) benchmarks/ingest.py
	$(PY) benchmarks/twin_latency.py
	$(PY) benchmarks/drift.py
	$(PY) benchmarks/load.py

# where a light and an estimation pass spend their time (cProfile tables and medians)
profile: $(STAMP)
	$(PY) benchmarks/pass_profile.py

# the paper's Tables 1-5 on 100 held-out episodes each, ours beside the paper's: docs/results.md and
# docs/results/*.png (the shipped policies; the episodes as Ray tasks on a local Ray, the same numbers)
results: $(STAMP)
	$(PY) benchmarks/results.py --episodes 100 --ray

clean:
	rm -rf $(VENV) runs data .pytest_cache

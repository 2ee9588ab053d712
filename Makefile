# The two commands of the README: `make demo` and `make test` (lint, mypy on toolkit/ as
# configured in pyproject.toml, then the tests).
# Each creates .venv when it is missing; torch is pinned to the CPU build by constraints.txt.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Prefer a local wheel directory where the machine has one (it holds the CPU torch wheel).
PIP_LOCAL := $(if $(wildcard /opt/wheels),--find-links /opt/wheels,)
PIP := $(BIN)/pip install -c constraints.txt $(PIP_LOCAL)

# Small matrices everywhere: multithreaded BLAS only oversubscribes the cores (a 3x3 expm ran
# ~100x slower with several BLAS threads on a loaded 2-core machine).
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: demo test lint format docs docs-serve bench clean

$(BIN)/.installed: pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(PIP) --upgrade pip
	$(PIP) "torch==2.13.0"
	$(PIP) -e ".[dev,docs]"
	touch $@

demo: $(BIN)/.installed
	$(BIN)/sacpid demo
	@echo
	@echo "Shipped SAC policy (paper setting) against the fixed-gain baselines (hand-tuned,"
	@echo "certified nominal, tuned fixed stance/swing schedule), held-out seeds. The policy and"
	@echo "the tuned schedule were trained and tuned in the legacy margin-certified set"
	@echo "(data/gainsets/solo12_scheduled.json), not in a switching-certified one; their"
	@echo "metadata acknowledges it (a notice on stderr), the nominal baseline is the"
	@echo "switching-certified data/gainsets/solo12_switching.json:"
	$(BIN)/sacpid evaluate --policy sac=data/policies/sac_paper \
		--baselines hand,nominal,tuned=data/baselines/tuned_paper_scheduled.json \
		--episodes 1 --seed 10000 --terrain flat,rough:1 --seconds 5
	@echo
	@echo "Shipped SAC policy (feedforward setting, started at the tuned schedule) against the"
	@echo "same baselines, held-out seeds:"
	$(BIN)/sacpid evaluate --policy sac=data/policies/sac_ff --feedforward \
		--baselines hand,nominal,tuned=data/baselines/tuned_ff_scheduled.json \
		--episodes 1 --seed 10000 --terrain flat,rough:1 --seconds 5
	@echo
	@echo "Go1, the second robot (a robots.toml entry): its shipped switching-certified set,"
	@echo "re-checked on load, trotting in PyBullet:"
	$(BIN)/sacpid simulate --robot go1 --gains nominal \
		--gainset data/gainsets/go1_switching.json --seconds 2

test: $(BIN)/.installed
	$(BIN)/ruff check toolkit tests benchmarks
	$(BIN)/ruff format --check toolkit tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

lint: $(BIN)/.installed
	$(BIN)/ruff check toolkit tests benchmarks

format: $(BIN)/.installed
	$(BIN)/ruff format toolkit tests benchmarks
	$(BIN)/ruff check --fix toolkit tests benchmarks

# The docs site (mkdocs.yml): figures, the CLI and API reference and the reproduction tables
# are generated at build time by docs/hooks, so they cannot drift from the code.
docs: $(BIN)/.installed
	$(BIN)/ruff check docs/hooks
	$(BIN)/ruff format --check docs/hooks
	$(BIN)/mkdocs build --strict

docs-serve: $(BIN)/.installed
	$(BIN)/mkdocs serve

bench: $(BIN)/.installed
	$(BIN)/python benchmarks/margins.py
	$(BIN)/python benchmarks/certify.py
	$(BIN)/python benchmarks/env.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/pid.py
	$(BIN)/python benchmarks/deploy.py

clean:
	rm -rf $(VENV) build *.egg-info

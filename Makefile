# make run: set up and train DDFG on HO-Predator-Prey with the default config.
# make test: set up and pass the test suite (what .ci/run calls).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# pytest-xdist workers: most slow tests wait on child processes, so two workers overlap them
# on two cores; PYTEST_WORKERS=0 runs in one process (clearer tracebacks when debugging)
PYTEST_WORKERS ?= 2

.PHONY: run test bench lint setup clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, pinned: the local CPU build, never a CUDA download.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/ddfg train $(ARGS)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python -m bench.run_all $(if $(BASELINE),--baseline $(BASELINE))

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) .pytest_cache

# make compose-test: build the images (no registry, no CUDA torch) and smoke-test
# docker-compose.yml end to end, bounded (< 15 min); see docs/deploy.md.
.PHONY: compose-test
compose-test:
	timeout -k 30 870 bash deploy/compose-test.sh

# make cluster-test: a Ray head (the learner) and two Ray workers (the actors) as containers
# on a network of their own; loses a worker, then the learner; bounded (< 15 min), through
# the same offline image path; see docs/deploy.md.
.PHONY: cluster-test
cluster-test:
	timeout -k 30 870 bash deploy/cluster/cluster-test.sh

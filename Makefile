# Two entry points for a fresh machine: `make demo` and `make test`. Both set everything up first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PACKAGES := -e shared -e services/actor[bullet,record,video] -e services/learner -e services/api[postgres] -e services/launcher -e services/cli
STAMP := $(VENV)/.steady-installed
SOURCES := shared/pyproject.toml services/actor/pyproject.toml services/learner/pyproject.toml \
           services/api/pyproject.toml services/launcher/pyproject.toml services/cli/pyproject.toml \
           requirements-dev.txt Makefile

.PHONY: setup demo check test lint bench browser postgres compose-test

setup: $(STAMP)

# torch first, pinned: that takes the CPU build on this disk instead of a multi-GB CUDA build.
$(STAMP): $(SOURCES)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet $(PACKAGES) -r requirements-dev.txt
	# RL Zoo's own hyperparams/sac.yml for tests/shared/params/test_hyperparams.py (data only: --no-deps)
	$(BIN)/python -m pip install --quiet --no-deps rl_zoo3==2.9.2
	touch $(STAMP)

# A short real training run: one learner and two actors on Pendulum-v1 over an embedded Zenoh peer,
# each actor at a fixed 50 Hz, 6000 steps in all (about two minutes on two cores).
demo: setup
	$(BIN)/steady-local --env Pendulum-v1 --hyperparams configs/sac.yml --hyperparams-entry Pendulum-demo \
		--actors 2 --control-hz 50

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The dashboard test drives Debian's chromium headless through Debian's chromedriver (never a download).
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			chromium chromium-driver; }

# tests/api also run against a throwaway PostgreSQL server that their fixtures start from Debian's
# server binaries (tests/api/postgres.py); the package's own cluster is not used.
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			postgresql; }

# The quick tier while you work: lint, types and every in-process test (`pytest -m "not process"`,
# tests/conftest.py), under 3 minutes on 2 cores. `make test` is the whole suite, as CI runs it.
check: lint
	$(BIN)/pytest -m "not process"

# Two pytest-xdist workers, one per core: three were faster on a quiet machine (12.2 min) but on a loaded
# one stretched tests with deadlines past them (docs/benchmarks.md section 20 has the figures).
test: lint browser postgres
	$(BIN)/pytest -n 2 --dist loadgroup --durations=40

# `docker compose up` for real (not part of `make test`): builds the images, brings compose.yaml up
# with configs/compose-test-run.json and checks it end to end, then `down -v` (scripts/compose_test.py;
# needs a Docker engine with the compose plugin; about 10 minutes from a cold cache).
compose-test:
	$(PYTHON) scripts/compose_test.py

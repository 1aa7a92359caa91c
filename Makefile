# auv_nacfb developer commands. `make` alone lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV ?= .venv
PY = $(VENV)/bin/python
PIP = $(VENV)/bin/pip --disable-pip-version-check
PYTHON3 ?= python3
LINT_PATHS ?= auv_nacfb test setup.py docs/import_graph.py
PYTEST_ARGS ?=
BENCH_ARGS ?=
TUNE_ARGS ?=
BENCHMARK_ARGS ?=

# ros_wheels_bootstrapper re-execs each venv Python once with LD_LIBRARY_PATH set, and marks
# that with this variable. Inherited from another venv's Python it would skip our bootstrap.
unexport _ROS_WHEELS_BOOTSTRAP_COMPLETE

.PHONY: help venv demo demo-two test lint bench bench-batch bench-realtime bench-bridge tune benchmark import-graph clean distclean

help:  ## list the targets
	@echo 'usage: make <target> [VENV=.venv] [PYTEST_ARGS=...]'
	@awk -F':.*## ' '/^[a-z][a-z-]*:.*## / {printf "  %-10s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

# The stamp is newer than every input once the venv holds the pinned requirements and the
# package (editable). auv_nacfb/__init__.py holds the version the installed metadata records.
$(VENV)/.installed: requirements.txt setup.py setup.cfg package.xml auv_nacfb/__init__.py
	test -x $(PY) || $(PYTHON3) -m venv $(VENV)
	$(PIP) install -r requirements.txt
	$(PIP) install --no-deps --no-build-isolation -e .
	touch $@

venv: $(VENV)/.installed  ## create or update the virtualenv (pinned requirements + package)

demo: venv  ## the paper's spiral through the ROS 2 node graph into runs/demo (LIVE=1, ARRANGEMENT=separate)
	$(VENV)/bin/auv-nacfb demo --out runs/demo$(if $(LIVE), --live)$(if $(ARRANGEMENT), --arrangement $(ARRANGEMENT))

demo-two: venv  ## two vehicles (NACFB, SMC) in one graph into runs/two_vehicles (LIVE=1: + Foxglove)
	$(VENV)/bin/auv-nacfb demo --two-vehicles --out runs/two_vehicles$(if $(LIVE), --live)

# Lint and tests both run, so one report shows every problem; either failing fails `make test`.
test: venv  ## lint, then run the whole test suite (PYTEST_ARGS='-m "not slow"' ...)
	@status=0; \
	echo '$(VENV)/bin/ruff check $(LINT_PATHS)'; \
	$(VENV)/bin/ruff check $(LINT_PATHS) || status=1; \
	echo '$(PY) -m pytest $(PYTEST_ARGS)'; \
	$(PY) -m pytest $(PYTEST_ARGS) || status=1; \
	if [ $$status -ne 0 ]; then echo 'make test: FAILED (lint or tests, see above)' >&2; fi; \
	exit $$status

lint: venv  ## ruff check only
	$(VENV)/bin/ruff check $(LINT_PATHS)

bench: venv  ## loop, graph vs floor, latency, bags, memory -> runs/bench/bench.json (BENCH_ARGS=--compare OLD.json)
	$(PY) -m auv_nacfb.bench $(BENCH_ARGS)

tune: venv  ## tune every controller's free gains, same tuner and budget -> runs/tune (TUNE_ARGS=--budget 120)
	$(VENV)/bin/auv-nacfb tune $(TUNE_ARGS)

benchmark: venv  ## fair benchmark: paper/shipped/tuned rows on the held-out suite -> runs/benchmark/leaderboard.md (BENCHMARK_ARGS=--all)
	$(VENV)/bin/auv-nacfb benchmark --tuned runs/tune $(BENCHMARK_ARGS)

bench-batch: venv  ## batched engine: scaling with N, the 1000-run Monte Carlo, batched vs alone -> runs/bench/batch.json
	$(PY) -m auv_nacfb.bench_batch $(BENCH_ARGS)

bench-realtime: venv  ## realtime graph latency benchmark (python -m auv_nacfb.bench_realtime $(BENCH_ARGS))
	$(PY) -m auv_nacfb.bench_realtime $(BENCH_ARGS)

bench-bridge: venv  ## foxglove_bridge: messages per channel and added CPU (test/bench_bridge.py $(BENCH_ARGS))
	$(PY) test/bench_bridge.py $(BENCH_ARGS)

import-graph: venv  ## print the package's import graph; rewrite docs/import_graph.{txt,png}
	$(PY) docs/import_graph.py --write

clean:  ## remove build artefacts and caches (keeps the venv and runs/)
	rm -rf build dist install log .pytest_cache .ruff_cache *.egg-info
	find . -path ./$(VENV) -prune -o -type d -name __pycache__ -prune -exec rm -rf {} +

distclean: clean  ## clean, and remove the venv and runs/
	rm -rf $(VENV) runs

# pneu-rig: `make run` runs the 27-trial experiment on the node graph, `make test` runs every test.
# Both set everything up first (make setup): a Python 3.11 venv with the pinned dependencies of
# requirements.lock, then a colcon build of ros2_ws. Re-running setup with nothing changed is a no-op.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
WS := ros2_ws
VENV_STAMP := $(VENV)/.lock-installed
BUILD_STAMP := $(WS)/install/.build-stamp
SOURCES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' 2>/dev/null)
IN_ENV := source tools/env.sh &&

.PHONY: setup build-locked run test test-fast lint bench lock clean image colcon-test image-test

setup: $(BUILD_STAMP)

$(VENV_STAMP): requirements.lock
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -r requirements.lock
	$(VENV)/bin/python -m pip check --disable-pip-version-check
	@touch $@

$(BUILD_STAMP): $(VENV_STAMP) $(SOURCES)
	@# One build at a time (two shells, or make test while make run builds, would write the same
	@# build/ and install/ folders at once).
	flock $(WS)/.build.lock $(MAKE) --no-print-directory build-locked

build-locked:
	cd $(WS) && ../$(VENV)/bin/colcon build --event-handlers console_direct- parallel_status- console_start_end-
	@# numba's cache knows a function's own file only: the batch loop compiled with an older
	@# kernel.py would be loaded again. So any source change compiles everything once, here,
	@# and the nodes start without compiling.
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
	$(IN_ENV) python tools/warm_numba.py
	@touch $(BUILD_STAMP)

run: setup
	$(IN_ENV) python tools/launch_graph.py --results results

# Two passes: everything that starts no node graph on both cores (pytest-xdist), then the node
# graphs one at a time (their realtime loops must not share the cores with a stiff solver). Both
# passes run; the status is the first failure's.
test: setup
	@status=0; \
	$(IN_ENV) python -m pytest -n 2 -m "not graph" || status=$$?; \
	$(IN_ENV) python -m pytest -m graph || status=$$?; \
	exit $$status

test-fast: setup
	$(IN_ENV) python -m pytest -n 2 -m "not slow and not graph"

colcon-test: setup           # the package tests as colcon runs them
	$(IN_ENV) cd $(WS) && colcon test --event-handlers console_direct- && colcon test-result --all

image:                       # needs a Docker engine; not part of make test or CI
	docker build -f docker/Dockerfile -t pneu-rig .

# The PyPI image built with podman and the graph run in three containers (docker/image_test.sh;
# CI runs it after make test). Installs podman with apt when missing and root; caches outside
# the clone, in /var/cache/pneu-rig.
image-test:
	bash docker/image_test.sh

lint: setup
	$(IN_ENV) ruff check .

bench: setup
	$(IN_ENV) python bench/run_all.py --graphs

# Re-resolve requirements.in into exact pins (needs the package registry).
lock:
	$(PYTHON) -m venv /tmp/pneu-rig-lock && /tmp/pneu-rig-lock/bin/python -m pip install --quiet --upgrade pip
	/tmp/pneu-rig-lock/bin/python -m pip install --dry-run --ignore-installed --quiet --report /tmp/pneu-rig-lock/report.json -r requirements.in
	/tmp/pneu-rig-lock/bin/python tools/write_lock.py /tmp/pneu-rig-lock/report.json requirements.lock

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log

# Two entry points do all set-up on a fresh machine (see README):
#   make demo   - live demo on the built-in simulator
#   make test   - the whole test suite
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.stamp

# DDS discovery never leaves the machine (project rule).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup test test-all demo clean

$(VENV)/.stamp-base: requirements.txt
	@echo "==> creating virtual environment in $(VENV)"
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "==> installing Python dependencies (requirements.txt)"
	@$(PIP) install -q --upgrade pip
	@$(PIP) install -q -r requirements.txt
	@touch $@

$(STAMP): $(VENV)/.stamp-base src/vehicle_estimator/setup.py src/vehicle_source_sim/setup.py
	@echo "==> installing vehicle_source_sim and vehicle_estimator (editable)"
	@$(PIP) install -q --no-deps --no-build-isolation -e src/vehicle_source_sim -e src/vehicle_estimator
	@touch $@

setup: $(STAMP)

test: setup
	@echo "==> running the test suite"
	@$(PY) -m pytest

test-all: setup
	@$(PY) -m pytest -m ""

clean:
	rm -rf $(VENV) build install log

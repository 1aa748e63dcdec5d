# Two commands do all the set-up on a fresh machine with Python 3 and make:
#   make demo   - create .venv if missing, install the project, plan the thesis's obstacle case
#   make test   - the same set-up, then the test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.alpha5-installed
PYTEST_ARGS ?=

.PHONY: demo test test-all install clean urdf bench

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m alpha5_planner demo

# Browser test of the viewer page needs Chromium:  apt-get update && apt-get install -y chromium
test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

test-all: $(STAMP)
	$(PY) -m pytest -m "slow or not slow"

urdf: $(STAMP)
	$(PY) scripts/generate_urdf.py

bench: $(STAMP)
	$(PY) -m alpha5_planner bench --quick

clean:
	rm -rf $(VENV) build dist *.egg-info

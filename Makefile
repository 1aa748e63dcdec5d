# Two commands do all the set-up on a fresh machine with Python 3 and make:
#   make demo   - create .venv if missing, install the project, plan the thesis's obstacle case
#   make test   - the same set-up, then the test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.alpha5-installed
PYTEST_ARGS ?=

.PHONY: demo test test-all install clean urdf bench coverage mutate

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

# Line and branch coverage of the default suite; the safety modules' numbers are in docs/testing.md.
coverage: $(STAMP)
	@mkdir -p out
	$(PY) -m pytest --cov=alpha5_planner --cov-branch --cov-report=term-missing:skip-covered \
		--cov-report=json:out/coverage.json $(PYTEST_ARGS)
	$(PY) scripts/coverage_table.py out/coverage.json

# Mutation testing of the safety modules (opt-in, slow, not CI): MODULES="protocol linesearch" for some.
MUTATE_NICE ?= nice -n 15
mutate: $(STAMP)
	$(MUTATE_NICE) $(PY) scripts/mutate.py $(MODULES)

urdf: $(STAMP)
	$(PY) scripts/generate_urdf.py

bench: $(STAMP)
	$(PY) -m alpha5_planner bench --quick

clean:
	rm -rf $(VENV) build dist *.egg-info

# Quick start: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv and install the pinned set on first use: the service (.) and its lab (lab/).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: install test image-test demo bench clean schemas

install: $(STAMP)

$(STAMP): pyproject.toml lab/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]' -e ./lab
	touch $(STAMP)

# Kernels compiled (or loaded) once before the tests, so that no service under test compiles them
# against its start-up bound; then the tests that bound no time on both cores, then the serial ones.
test: $(STAMP)
	$(PY) -c 'from slopemap import compiled; print("kernels:", compiled.warm_up())'
	$(PY) -m pytest -q -n 2 --dist worksteal -m 'not serial' --durations=10
	$(PY) -m pytest -q -m serial --durations=10

# Build the image from the Dockerfile with podman and run it as a vehicle would (tests/image).
image-test: $(STAMP)
	$(PY) -m pytest -q -s -p no:cacheprovider tests/image

demo: $(STAMP)
	$(VENV)/bin/slopemap demo

bench: $(STAMP)
	$(VENV)/bin/slopemap bench

schemas: $(STAMP)
	$(VENV)/bin/slopemap schemas --out schemas

clean:
	rm -rf $(VENV) build *.egg-info service/*.egg-info lab/*.egg-info .pytest_cache .hypothesis

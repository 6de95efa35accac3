# Quick start: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv and install the pinned set on first use: the service (.) and its lab (lab/).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: install test demo bench clean schemas

install: $(STAMP)

$(STAMP): pyproject.toml lab/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]' -e ./lab
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/slopemap demo

bench: $(STAMP)
	$(VENV)/bin/slopemap bench

schemas: $(STAMP)
	$(VENV)/bin/slopemap schemas --out schemas

clean:
	rm -rf $(VENV) build *.egg-info service/*.egg-info lab/*.egg-info .pytest_cache .hypothesis

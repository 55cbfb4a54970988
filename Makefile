# Two set-up commands: `make run` (the wizard on the simulated rig) and `make test` (the suite).
# Each creates/updates .venv by itself.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/gantrycal serve --source sim

test: $(STAMP)
	bash scripts/ensure-chromium.sh
	bash scripts/ensure-pdf-tools.sh
	bash scripts/ensure-postgres.sh
	$(PY) -m ruff check .
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/accuracy.py

clean:
	rm -rf $(VENV) tests/artifacts

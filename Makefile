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

# make run PORT=8765 (default 8000); a taken port is named with the fix before anything starts
PORT ?= 8000
run: $(STAMP)
	$(VENV)/bin/gantrycal serve --source sim --port $(PORT)

test: $(STAMP)
	bash scripts/ensure-chromium.sh
	bash scripts/ensure-pdf-tools.sh
	$(PY) -m ruff check .
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/accuracy.py

clean:
	rm -rf $(VENV) tests/artifacts

# Two set-up commands: `make run` (the wizard on the simulated rig) and `make test` (the suite).
# Each creates/updates .venv by itself.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test test-mistakes lint bench soak clean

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
	bash scripts/ensure-postgres.sh
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2 --dist loadfile

test-mistakes: $(STAMP)
	GANTRYCAL_MISTAKE_SWEEP=1 $(PY) -m pytest -q tests/core/test_consistency.py

bench: $(STAMP)
	$(PY) benchmarks/accuracy.py

# the long reliability runs (docs/reliability.md): 50 SIGKILLs, 10 000 cases per parser fuzzer
# (one niced process each, one after another),
# a long schemathesis run, 60 s of PLC load per phase (~25 min on 2 cores)
soak: $(STAMP)
	$(PY) benchmarks/crash_soak.py --kills 50 --seed 1
	$(PY) benchmarks/fuzz_soak.py --examples 10000
	GANTRYCAL_SCHEMATHESIS_EXAMPLES=50 GANTRYCAL_SCHEMATHESIS_MAX_TIME=600 \
		$(PY) -m pytest -q tests/hardening/test_schemathesis.py
	$(PY) benchmarks/plc_load.py --seconds 60

clean:
	rm -rf $(VENV) tests/artifacts

"""schemathesis against our OpenAPI on a real server (sim source): every phase (examples,
coverage, fuzzing, stateful); no 5xx, status codes, content types and bodies as documented.

CI runs a short pass; ``make soak`` a long one (``GANTRYCAL_SCHEMATHESIS_EXAMPLES``,
``GANTRYCAL_SCHEMATHESIS_MAX_TIME``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks._live import Server

pytestmark = pytest.mark.slow
CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,"
          "response_schema_conformance")


def test_schemathesis_all_phases_no_5xx_and_responses_match_the_schema(tmp_path):
    st = shutil.which("st", path=str(Path(sys.executable).parent))
    assert st, "schemathesis is a dev dependency (pyproject.toml)"
    examples = os.environ.get("GANTRYCAL_SCHEMATHESIS_EXAMPLES", "2")
    max_time = os.environ.get("GANTRYCAL_SCHEMATHESIS_MAX_TIME", "20")
    with Server(tmp_path / "data", "--source", "sim") as server:
        p = subprocess.run(
            [st, "run", f"http://127.0.0.1:{server.port}/openapi.json",
             "--phases", "examples,coverage,fuzzing,stateful", "--checks", CHECKS,
             "-n", examples, "--max-time", max_time, "--seed", "1", "--workers", "1",
             "--generation-database", "none", "--request-timeout", "30", "--no-color"],
            capture_output=True, text=True, timeout=int(max_time) + 240, cwd=tmp_path)
    tail = p.stdout[-6000:]
    assert p.returncode == 0, tail + p.stderr[-2000:]
    assert "Stateful" in p.stdout and " passed" in p.stdout, tail

"""A short real slice of benchmarks/crash_soak.py: SIGKILLs of a live server mid-flow, every
acknowledged write re-read after each restart, the flow finished (``make soak``: 50 kills)."""

from __future__ import annotations

import pytest

from benchmarks import crash_soak

pytestmark = pytest.mark.slow


def test_sigkill_mid_flow_loses_no_acknowledged_write(capsys):
    assert crash_soak.main(["--kills", "3", "--seed", "5", "--max-delay", "4"]) == 0
    out = capsys.readouterr().out
    assert "0 lost" in out and "3 SIGKILLs" in out, out

"""Shared fixtures. Real public data lives outside the project (../shared/data/real)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = Path(os.environ.get("GANTRYCAL_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
ARTIFACTS = ROOT / "tests" / "artifacts"
# the tests read the CLI's English: a shell's GANTRYCAL_LANG=zh-CN (cli/say.py) must not leak in
os.environ.pop("GANTRYCAL_LANG", None)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Folder of real public data; tests that need it skip with a reason when it is absent."""
    if not (REAL_DATA / "README.md").is_file():
        pytest.skip(f"real data folder {REAL_DATA} is absent (it is not part of a user's clone)")
    return REAL_DATA


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS

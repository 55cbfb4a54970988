"""The JSON Schema of session.json agrees with what read_bundle accepts, and writes."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from calib_core.formats import bundle
from calib_core.formats.intrinsics import CAMERA_KEYS

from .conftest import synthetic_session

ROOT = Path(__file__).resolve().parents[3]
SCHEMA = json.loads((ROOT / "calib_core" / "schemas" / "session.schema.json").read_text())


def test_schema_keys_match_the_reader():
    d = SCHEMA["$defs"]
    assert set(SCHEMA["properties"]) == set(bundle.TOP_KEYS)
    assert set(d["section"]["properties"]) == set(bundle.SECTION_KEYS)
    assert set(d["touch"]["properties"]) == set(bundle.TOUCH_KEYS)
    assert set(d["station"]["properties"]) == set(bundle.STATION_KEYS)
    assert set(d["camera"]["properties"]) == set(CAMERA_KEYS)
    assert SCHEMA["properties"]["format"]["const"] == bundle.FORMAT
    assert SCHEMA["properties"]["version"]["const"] == bundle.VERSION


def test_written_session_json_uses_only_schema_keys():
    doc = json.loads(bundle.bundle_files(synthetic_session(0))["session.json"])
    d = SCHEMA["$defs"]
    assert set(doc) <= set(SCHEMA["properties"])
    assert set(doc["board"]) <= set(d["board"]["properties"])
    for sec in ("calibration", "verification"):
        for st in doc[sec]["stations"]:
            assert set(st) <= set(d["station"]["properties"])
            for key in ("image", "cloud"):
                for pat in d["path"]["not"]["anyOf"]:
                    assert not re.search(pat["pattern"], st[key])


def test_formats_does_not_import_web_stack():
    code = ("import sys, calib_core.formats; bad = {'fastapi', 'pydantic', 'viser'} & "
            "set(sys.modules); print(sorted(bad))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[]"

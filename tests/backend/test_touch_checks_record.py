"""The touch checks are a named field of the session record (``SessionRec.touch_checks``),
stored in the session body; a session stored before, with them hidden in
``setup["_touch_checks"]``, is migrated when loaded (issue 13)."""

from __future__ import annotations

import json
import sqlite3

import numpy as np

from .conftest import API, make_client, new_session


def _flagged_session(c, sim_files) -> tuple[str, dict]:
    sid = new_session(c, board=sim_files.board)["id"]
    for k in "ABCD":
        base = sim_files.touches[k]
        if k == "B":
            base = (np.array(base) + [0, 1.5, 0]).tolist()  # B 1.5 mm off: flagged
        view = c.put(f"{API}/sessions/{sid}/touches/{k}", json={"base": base}).json()
    return sid, view


def _body(db, sid) -> dict:
    return json.loads(db.execute("SELECT body FROM sessions WHERE id=?", (sid,)).fetchone()[0])


def test_checks_are_a_record_field_and_legacy_setup_key_is_migrated(tmp_path, sim_files):
    with make_client(tmp_path, source="upload") as c:
        sid, view = _flagged_session(c, sim_files)
        checks = view["touch_checks"]
        assert len(checks) == 4 and any(not x["ok"] for x in checks if x["corner"] == "B")
    db = sqlite3.connect(tmp_path / "data" / "gantrycal.sqlite3")
    body = _body(db, sid)
    assert body["touch_checks"]["calibration"] == checks and "_touch_checks" not in body["setup"]
    # the same session as an older server stored it: the checks in the setup, no field
    body["setup"]["_touch_checks"] = body.pop("touch_checks")
    with db:
        db.execute("UPDATE sessions SET body=? WHERE id=?", (json.dumps(body), sid))
    with make_client(tmp_path, source="upload") as c:
        old = c.get(f"{API}/sessions/{sid}").json()
        assert old["touch_checks"] == checks and "_touch_checks" not in old["setup"]
        touch = next(s for s in old["steps"] if s["step"] == "touch")
        assert touch["reason"] == "corner_flagged", touch  # read from the migrated field
        # the next write stores the field, and the setup no longer carries the hidden key
        r = c.put(f"{API}/sessions/{sid}/touches/B", json={"base": sim_files.touches["B"]})
        assert r.status_code == 200 and all(x["ok"] for x in r.json()["touch_checks"])
    body = _body(db, sid)
    db.close()
    assert "_touch_checks" not in body["setup"]
    assert all(x["ok"] for x in body["touch_checks"]["calibration"])


def test_legacy_fix_history_in_setup_is_migrated_to_its_field():
    """``setup["_fixes"]`` (stored before ``SessionRec.fixes_applied``) becomes the field."""
    from backend.store_sql import session_from_rows

    fix = {"code": "swap_corners", "action": {"swap": ["A", "B"]}, "changes": {},
           "applied_at": 1.0, "revision": 7, "label": None, "done": ["A ↔ B"]}
    body = {"setup": {"board": {"rows": 4}, "_fixes": [fix]}}
    rec = session_from_rows(("s1", 0.0, 0.0, 8, "touching", json.dumps(body)), [], [])
    assert rec.fixes_applied == [fix] and "_fixes" not in rec.setup
    body = {"setup": {}, "fixes_applied": [fix]}
    rec = session_from_rows(("s1", 0.0, 0.0, 8, "touching", json.dumps(body)), [], [])
    assert rec.fixes_applied == [fix]

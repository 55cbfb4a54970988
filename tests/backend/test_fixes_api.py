"""Gross mistakes through the API: named at touch time, refused at solve (422), fixed in one call.

Uses the upload client with the shared simulated session's files (no re-rendering): the
mistakes are made by what is uploaded (corner names swapped, PX/PY TCPs exchanged).
"""

from __future__ import annotations

import numpy as np

from calib_core.catalog import wizard_keys

from .conftest import API, new_session, rotation_error_deg, touch_all, upload_station

MIRROR = {"A": "C", "B": "D", "C": "A", "D": "B"}


def _mirrored_touches(sim_files):
    return {k: sim_files.touches[MIRROR[k]] for k in "ABCD"}


def test_a_mirror_is_named_as_soon_as_p0_is_captured(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    view = touch_all(c, sid, _mirrored_touches(sim_files))
    assert view["consistency"] is None  # no camera data yet: nothing to tell
    r = upload_station(c, sid, "P0", sim_files.stations["P0"])
    assert r.status_code == 200, r.text
    cons = r.json()["consistency"]
    assert cons["checked"] and not cons["consistent"]
    assert cons["code"] == "corners_mirrored"
    assert [a["code"] for a in cons["alternatives"]] == ["corners_columns_reversed"]
    assert cons["fix"] is None  # rows or columns: PX/PY will tell
    assert r.json()["next_action"]["code"] == "fix_mistake"


def test_mirrored_names_refused_at_solve_then_fixed_in_one_call(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, _mirrored_touches(sim_files))
    for name, f in sim_files.stations.items():
        assert upload_station(c, sid, name, f).status_code == 200
    r = c.post(f"{API}/sessions/{sid}/solve")
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["code"] == "inconsistent_data" and body["mistake"] == "corners_mirrored"
    assert body["message_code"] == "corners_mirrored" and body["problems"]
    fix = body["fix"]
    assert fix["action"] == "rename_corners"
    assert fix["apply"]["url"] == f"{API}/sessions/{sid}/fixes/corners_mirrored/apply"
    # the session view offers the same fix
    view = c.get(f"{API}/sessions/{sid}").json()
    assert view["consistency"]["fix"]["apply"] == fix["apply"]
    # a fix that is not offered is refused (409) and changes nothing
    r = c.post(f"{API}/sessions/{sid}/fixes/stations_swapped/apply")
    assert r.status_code == 409 and r.json()["code"] == "fix_not_offered"
    rev = view["revision"]
    r = c.post(fix["apply"]["url"], headers={"If-Match": str(rev)})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["consistency"]["consistent"]
    assert out["fixes_applied"][-1]["code"] == "corners_mirrored"
    assert out["touches"]["A"]["base"] == sim_files.touches["A"]
    r = c.post(f"{API}/sessions/{sid}/solve")
    assert r.status_code == 200, r.text
    true = np.asarray(sim_files.truth["cam2tool"])
    res = r.json()["result"]
    assert rotation_error_deg(res["R"], true[:3, :3]) < 0.05
    assert np.linalg.norm(np.asarray(res["T"]) - true[:3, 3]) < 0.3
    # the history survives a reload
    assert c.get(f"{API}/sessions/{sid}").json()["fixes_applied"][0]["action"] == \
        "rename_corners"



def test_a_refused_bundle_offers_no_dead_route_and_says_where_to_fix(client, sim_files):
    """A bundle whose solve names a fixable mistake is not stored: its 422 carries the fix
    without an apply route (the session it would apply to is gone) and says where to fix it."""
    from dataclasses import replace

    from calib_core.formats import bundle_to_zip_bytes

    s = sim_files.session
    mirrored = replace(s, touches=[replace(t, corner=MIRROR[t.corner]) for t in s.touches])
    r = client.post(f"{API}/bundles", params={"filename": "line3.zip"},
                    content=bundle_to_zip_bytes(mirrored),
                    headers={"content-type": "application/zip"})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["mistake"] == "corners_mirrored"
    assert body["fix"]["action"] == "rename_corners" and "apply" not in body["fix"]
    codes = [i["code"] for i in body["hint_items"]]
    assert codes == ["hint_rename_corners", "bundle_fix_not_stored"]
    assert "line3.zip was not stored" in body["hint"] and "--apply-fix" in body["hint"]
    assert client.get(f"{API}/sessions").json() == []

def test_swapped_px_py_fixed_by_the_api(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    px, py = sim_files.stations["PX"], sim_files.stations["PY"]
    upload_station(c, sid, "P0", sim_files.stations["P0"])
    upload_station(c, sid, "PX", px, tcp=py[0])
    r = upload_station(c, sid, "PY", py, tcp=px[0])
    assert r.status_code == 200, r.text
    cons = r.json()["consistency"]
    assert cons["code"] == "stations_swapped" and cons["fix"]["action"] == "swap_tcps"
    r = c.post(cons["fix"]["apply"]["url"])
    assert r.status_code == 200, r.text
    st = {s["name"]: s["tcp"] for s in r.json()["stations"]}
    assert st["PX"] == px[0] and st["PY"] == py[0]
    assert c.post(f"{API}/sessions/{sid}/solve").status_code == 200


def test_a_clean_session_is_not_accused(upload_client, sim_files):
    c = upload_client
    sid = new_session(c, board=sim_files.board)["id"]
    touch_all(c, sid, sim_files.touches)
    for name, f in sim_files.stations.items():
        view = upload_station(c, sid, name, f).json()
        assert view["consistency"]["consistent"], view["consistency"]
        assert view["next_action"]["code"] != "fix_mistake"


def test_every_consistency_sentence_has_both_templates_and_the_english_one_is_exact():
    """Every sentence the analysis writes (findings, hints, fixes, disagreements), for every
    mistake, rendered from frontend/i18n/en.json the way the wizard renders it, gives back the
    server's English text; zh-CN has the same template."""
    import json
    import re
    from pathlib import Path

    from calib_core.board import Board
    from calib_core.consistency import analyse
    from tests.core.test_consistency import EXPECTED, PLANS, inject, observe, rig

    i18n = Path(__file__).resolve().parents[2] / "frontend" / "i18n"
    en = {**json.loads((i18n / "en.json").read_text(encoding="utf-8")), **wizard_keys("en")}
    zh = {**json.loads((i18n / "zh-CN.json").read_text(encoding="utf-8")),
          **wizard_keys("zh-CN")}

    def code(o):
        return o.get("message_code") or o["code"]

    def say(o):
        tpl = en[f"msg.{code(o)}"]
        p = {k: (", ".join(v) if isinstance(v, list) else say(v) if isinstance(v, dict)
                 else str(v)) for k, v in o["params"].items()}
        return re.sub(r"\{(\w+)\}", lambda m: p[m.group(1)], tpl)

    def sentences(x):
        if isinstance(x, dict):
            if {"code", "params", "message"} <= set(x) and isinstance(x["params"], dict):
                yield x
            for v in x.values():
                yield from sentences(v)
        elif isinstance(x, list):
            for v in x:
                yield from sentences(v)

    seen = set()
    for plan in PLANS:
        for mistake in [*EXPECTED, "two"]:
            board = Board(cols=4, rows=10) if mistake == "corners_rotated_180" else Board()
            rng, R, T, b = rig(1, board)
            st, to = observe(rng, board, R, T, b, PLANS[plan][:1] if mistake == "two" and
                             plan == "paper" else PLANS[plan])
            st, to = inject("corners_mirrored" if mistake == "two" else mistake, board, b,
                            st, to, rng)
            report = analyse(board, to[:3] if mistake == "two" else to, st)
            err = report.error()
            for s in sentences([report.to_dict(), err.to_dict()["hint_items"],
                                {"code": err.fields["message_code"],
                                 "params": err.fields["params"], "message": err.message}]):
                if not s["message"] or not code(s):
                    continue
                assert f"msg.{code(s)}" in en and f"msg.{code(s)}" in zh, code(s)
                assert say(s) == s["message"], (code(s), say(s), s["message"])
                seen.add(code(s))
    assert len(seen) >= 20, sorted(seen)

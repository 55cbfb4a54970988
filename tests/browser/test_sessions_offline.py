"""Offline bundle path, bad files, language switch, resume after a restart, token prompt."""

from __future__ import annotations

import json
import urllib.request
import zipfile
from pathlib import Path

import numpy as np
import pytest
from server import LiveServer
from wizard import (
    continue_to,
    create_session,
    idle,
    no_error,
    open_wizard,
    shot,
    tap,
    touch_all_on_sim,
)

from calib_core.formats.images import encode_png

pytestmark = pytest.mark.browser
ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_sessions" / "nominal"


def get_json(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def bundle_zip(tmp_path_factory) -> Path:
    """The nominal sample session as a zip, or a simulated one when the samples are absent."""
    out = tmp_path_factory.mktemp("bundle") / "session.zip"
    if (SAMPLE / "session.json").is_file():
        with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
            for p in sorted(SAMPLE.rglob("*")):
                if p.is_file():
                    zf.write(p, p.relative_to(SAMPLE).as_posix())
        return out
    from calib_core.formats import write_bundle
    from calib_core.simulate import simulate_session

    session, truth = simulate_session(11)
    return write_bundle(session, out, ground_truth=truth)


def test_offline_bundle_opens_solved_session(tmp_path, make_page, shots, bundle_zip):
    # an offline PC: no simulator, no gateway (so no robot TCP either)
    srv = LiveServer(tmp_path / "data", source="upload").start()
    try:
        page = make_page()
        failed = []  # the walkthrough saw a 404 of GET /robot/tcp before any TCP existed
        page.on("response", lambda r: failed.append(f"{r.status} {r.url}")
                if r.status >= 400 else None)
        page.on("console", lambda m: failed.append(m.text) if m.type == "error" else None)
        open_wizard(page, srv.url)
        page.click("#nav-offline")
        assert page.locator("#bundle-drop").is_visible()
        shot(page, shots, "09-offline")
        page.set_input_files("#bundle-file", str(bundle_zip))
        page.wait_for_selector("#panel[data-step=verify] [data-testid=verdict]", timeout=60_000)
        idle(page)
        no_error(page)
        assert "PASS" in page.locator("[data-testid=verdict]").inner_text()
        # the same views as the live flow: all data steps done, the solve view has the matrix
        for step in ("touch", "capture", "solve", "vtouch", "vcapture", "verify"):
            assert page.locator(f".step[data-step={step}]").get_attribute("data-status") == "done"
        shot(page, shots, "10-offline-solved", viewer_wait_ms=3000)
        # the stepper takes the operator back to any done step
        page.click(".step[data-step=solve]")
        page.wait_for_selector("#panel[data-step=solve] [data-testid=matrix]")
        _noise_warning_names_the_setup_field(page)

        # the same session as a folder (README: "folder or zip"): packed in the page
        if (SAMPLE / "session.json").is_file():
            first = page.evaluate("S.sessionId")
            page.click("#nav-offline")
            page.set_input_files("#bundle-folder", str(SAMPLE))
            page.wait_for_function("id => S.sessionId && S.sessionId !== id", arg=first,
                                   timeout=60_000)
            page.wait_for_selector("#panel[data-step=verify] [data-testid=verdict]")
            no_error(page)
            assert "PASS" in page.locator("[data-testid=verdict]").inner_text()
            # the session list tells the two imports apart by what was uploaded
            page.click("#nav-sessions")
            for sid, name in ((first, bundle_zip.name), (page.evaluate("S.sessionId"),
                                                         SAMPLE.name)):
                cell = page.locator(f"tr[data-session='{sid}'] [data-testid=bundle-name]")
                assert cell.inner_text().strip() == f"⇪ {name}"
            shot(page, shots, "10b-sessions-bundle-names")
        assert not failed, failed
    finally:
        srv.stop()


def _noise_warning_names_the_setup_field(page) -> None:
    """The solver's noise warning as the server sends it: the wizard names its set-up field
    (in both languages), not the CLI's flag."""
    from calib_core.jsonable import jsonable
    from calib_core.solve import _noise_findings

    noise = {"prior": {"touch_mm": 0.02, "robot_mm": 0.005}, "touch_mm": 0.09,
             "robot_mm": 0.005, "source": {"touch": "estimated", "robot": "estimated"}}
    (d,) = [x.to_dict() for x in _noise_findings(noise)]
    assert "--touch-sigma" in d["message"]  # the CLI's wording stays
    text = page.evaluate("d => diagnosticText(d)", jsonable(d))
    assert "Touch accuracy, 1σ per axis (mm)" in text and "--" not in text, text
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'zh-CN'")
    text = page.evaluate("d => diagnosticText(d)", jsonable(d))
    assert "触碰精度" in text and "--" not in text, text
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'en'")


def test_bad_files_show_the_error_and_keep_the_session(live_server, make_page, shots,
                                                         tmp_path):
    page = make_page()
    open_wizard(page, live_server.url)
    create_session(page)
    touch_all_on_sim(page)
    sid = page.evaluate("S.sessionId")
    before = get_json(f"{live_server.url}/api/v1/sessions/{sid}")

    # a station upload with a cloud that is not a cloud
    continue_to(page, "capture")
    page.locator("details.upload summary").click()
    img = tmp_path / "P0.png"
    img.write_bytes(encode_png(np.full((544, 728), 128, np.uint8)))
    bad = tmp_path / "P0.npy"
    bad.write_bytes(b"this is not a point cloud")
    page.set_input_files("#station-files", [str(img), str(bad)])
    page.wait_for_selector("[data-action=upload-station]:not([disabled])")
    tap(page, "[data-action=upload-station]")
    box = page.locator("#error-box")
    assert box.is_visible()
    assert box.get_attribute("data-code") not in ("", "internal_error", "network", "client")
    assert page.locator("#error-hint").inner_text().strip() != ""
    # nothing lost: the chosen files are still there, the session is unchanged
    assert "P0.npy" in page.locator(".drop-files").inner_text()
    shot(page, shots, "11-bad-cloud-error")
    after = get_json(f"{live_server.url}/api/v1/sessions/{sid}")
    assert after["revision"] == before["revision"]
    assert sorted(after["touches"]) == ["A", "B", "C", "D"]

    # a "bundle" that is not a zip
    page.click("#nav-offline")
    junk = tmp_path / "notes.zip"
    junk.write_text("not a zip at all")
    page.set_input_files("#bundle-file", str(junk))
    idle(page)
    assert box.is_visible()
    assert "zip" in page.locator("#error-message").inner_text().lower()
    shot(page, shots, "12-bad-bundle-error")
    page.click("#error-close")
    assert not box.is_visible()
    # the open session is intact and still the one shown
    page.click("#nav-wizard")
    assert page.evaluate("S.sessionId") == sid
    listed = get_json(f"{live_server.url}/api/v1/sessions")
    assert [s["id"] for s in listed] == [sid]


def test_language_switch(live_server, make_page, shots):
    page = make_page()
    open_wizard(page, live_server.url)
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'zh-CN'")
    assert page.locator("#nav-wizard").inner_text() == "向导"
    assert "设置" in page.locator("#instruction-text").inner_text()
    create_session(page)
    assert "触碰圆 A" in page.locator("#instruction-text").inner_text()
    tap(page, "[data-action=touch-sim][data-corner=A]")
    no_error(page)
    tap(page, "[data-action=touch-sim][data-corner=B]")
    no_error(page)
    # the server's geometry-check sentence, written from the Chinese template
    page.wait_for_selector("table.checks tbody tr")
    assert "与标定板相符" in page.locator("table.checks").inner_text()
    # every string on the page came from the dictionary: no raw keys left
    text = page.locator("body").inner_text()
    for key in ("step.", "touch.", "common.", "status.", "nav.", "sim."):
        assert key not in text, f"untranslated key {key}… on the page"
    shot(page, shots, "13-zh-touch", viewer_wait_ms=1000)
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    assert page.locator("#nav-sessions").inner_text() == "会话"  # kept across a reload
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'en'")
    assert "circle C" in page.locator("#instruction-text").inner_text()


def test_resume_after_server_restart_and_session_list(tmp_path, make_page, shots):
    data = tmp_path / "data"
    srv = LiveServer(data).start()
    try:
        page = make_page()
        open_wizard(page, srv.url)
        create_session(page, operator="resume-test")
        for corner in "AB":
            tap(page, f"[data-action=touch-sim][data-corner={corner}]")
            no_error(page)
        sid = page.evaluate("S.sessionId")
        srv.stop()
        page.wait_for_selector("#live[data-state=down]", timeout=15_000)
        srv = LiveServer(data, port=srv.port).start()
        # the event stream reconnects by itself and the page reloads the session
        page.wait_for_selector("#live[data-state=on]", timeout=20_000)
        tap(page, "[data-action=touch-sim][data-corner=C]")
        no_error(page)
        page.reload()
        page.wait_for_selector("body[data-ready='1']")
        assert page.evaluate("S.sessionId") == sid
        assert page.locator(".corner-btn.ok").count() == 3
        assert "circle D" in page.locator("#instruction-text").inner_text()

        # the session list: a second session, then resume the first and delete the second
        page.click("#nav-sessions")
        page.click("#sessions-new")
        create_session(page, operator="second")
        second = page.evaluate("S.sessionId")
        page.click("#nav-sessions")
        page.wait_for_selector(f"tr[data-session='{sid}']")
        page.wait_for_selector(f"tr[data-session='{second}']")
        shot(page, shots, "14-sessions")
        tap(page, f"[data-action=resume][data-id='{sid}']")
        page.wait_for_selector("#panel[data-step=touch]")
        assert page.evaluate("S.sessionId") == sid
        page.click("#nav-sessions")
        page.locator(f"[data-action=delete][data-id='{second}']").click()
        page.click("#confirm-ok")
        page.wait_for_selector(f"tr[data-session='{second}']", state="detached")
        assert [s["id"] for s in get_json(f"{srv.url}/api/v1/sessions")] == [sid]
    finally:
        srv.stop()


def test_token_is_asked_once_per_tab(tmp_path, make_page):
    srv = LiveServer(tmp_path / "data", token="s3cret-token").start()
    try:
        page = make_page()
        open_wizard(page, srv.url)
        page.fill("#operator", "token-test")
        page.click("[data-action=create]")
        page.wait_for_selector("#token-dialog[open]")
        page.fill("#token-input", "s3cret-token")
        page.click("#token-ok")
        page.wait_for_selector("#panel[data-step=touch]")
        idle(page)
        no_error(page)
        # later writes use the kept token without asking
        tap(page, "[data-action=touch-sim][data-corner=A]")
        no_error(page)
        assert not page.locator("#token-dialog[open]").count()
        assert page.evaluate("sessionStorage.getItem('gantrycal.token')") == "s3cret-token"
    finally:
        srv.stop()


def test_a_bad_touch_is_flagged_and_touched_again(live_server, make_page, shots):
    page = make_page()
    open_wizard(page, live_server.url)
    create_session(page)
    for corner in "ABC":
        tap(page, f"[data-action=touch-sim][data-corner={corner}]")
        no_error(page)
    true_d = get_json(f"{live_server.url}/api/v1/sim/truth")["corners_base"]["D"]
    page.locator("[data-action=corner][data-corner=D]").click()
    for axis, value in zip("xyz", (true_d[0], true_d[1] + 1.0, true_d[2]), strict=True):
        page.fill(f"#touch_{axis}", f"{value:.3f}")
    tap(page, "[data-action=touch-typed][data-corner=D]")
    no_error(page)
    again = page.locator("table.checks [data-action=retouch][data-corner=D]")
    again.wait_for()
    assert page.locator(".corner-btn.warn[data-corner=D]").count() == 1
    assert page.locator(".step[data-step=touch]").get_attribute("data-status") == "warn"
    assert "touch D again" in page.locator(".touch-rec").inner_text()
    # the NEXT sentence and its button say the same: touch D again (not "capture P0")
    assert "touch D again" in page.locator("#instruction-text").inner_text()
    assert page.locator("[data-next-action]").get_attribute("data-next-action") == "touch-D"
    shot(page, shots, "15-touch-flagged")
    again.click()
    assert page.locator(".corner-ring.hi[data-corner=D]").count() == 1
    tap(page, "[data-action=touch-sim][data-corner=D]")
    no_error(page)
    page.wait_for_selector(".corner-btn.ok[data-corner=D]")
    assert page.locator("table.checks tr.warn").count() == 0
    assert page.locator(".step[data-step=touch]").get_attribute("data-status") == "done"

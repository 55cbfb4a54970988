"""The wizard on the shop floor (issue 14): the recommended plan driven by the PLC path, the one
next button always in view, nothing overflowing — at 1280×800, 1024×768 and 800×600, in English
and 简体中文. The whole flow runs at one size per language; the other sizes check every step of
a session prepared through the API."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from server import LiveServer
from shop_floor import LAYOUT_JS, SIZES, PlcPlayer, api, check_step, next_action
from wizard import no_error, open_wizard, shot

TIMEOUT_MS = 60_000

pytestmark = pytest.mark.browser

DOC_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
SETTLE_S = 0.2
SLOW_MS = 90_000


@pytest.fixture
def plc_server(tmp_path):
    srv = LiveServer(tmp_path / "data", plc_settle_s=SETTLE_S, require_operator=True).start()
    yield srv
    srv.stop()


def page_for(make_page, lang: str, size: str):
    w, h = SIZES[size]
    page = make_page(viewport={"width": w, "height": h})
    page.add_init_script(f"localStorage.setItem('gantrycal.lang', '{lang}')")
    return page


def press_next(page, expect: str | None = None) -> None:
    if expect is not None:
        got = next_action(page)
        assert got == expect, f"next action {got!r}, expected {expect!r}"
    page.locator("[data-next-action]").click()
    # a loaded machine (2 cores shared) can take long for one capture: wait generously
    page.wait_for_function("!document.body.classList.contains('busy')", timeout=SLOW_MS)
    no_error(page)


def wait_step(page, step: str) -> None:
    page.wait_for_selector(f"#panel[data-step={step}]", timeout=SLOW_MS)


def save(page, shots, name, docs: bool):
    p = shot(page, shots, name, viewer_wait_ms=600)
    if docs:
        DOC_IMG.mkdir(exist_ok=True)
        (DOC_IMG / p.name).write_bytes(p.read_bytes())


@pytest.mark.parametrize("lang,size", [("en", "1280x800"), ("zh-CN", "800x600")])
def test_recommended_plan_driven_by_the_plc(plc_server, make_page, shots, lang, size):
    page = page_for(make_page, lang, size)
    docs = lang == "en"
    tag = f"{lang}-{size}"
    open_wizard(page, plc_server.url)
    wait_step(page, "setup")
    assert page.locator("input[name=plan][value=recommended]").is_checked()
    check_step(page, "setup")
    # the operator is required: the next button refuses without one and says so
    page.locator("[data-next-action=create]").click()
    assert page.locator("#error-box").is_visible()
    page.fill("#operator", "Li Wei")
    page.locator("#error-close").click()
    save(page, shots, f"20-setup-{tag}", docs)
    press_next(page, "create")
    wait_step(page, "touch")

    for c in "ABCD":
        check_step(page, f"touch {c}")
        press_next(page, f"touch-{c}")
        page.wait_for_selector(f".corner-btn.ok[data-corner={c}]", timeout=TIMEOUT_MS)
    page.wait_for_selector("[data-testid=touch-verdict]")
    assert "0.20" in page.locator("[data-testid=touch-threshold]").inner_text()
    check_step(page, "touch done")
    save(page, shots, f"21-touch-{tag}", docs)
    press_next(page, "goto-capture")
    wait_step(page, "capture")
    page.wait_for_selector("[data-testid=plan-progress]")
    assert page.locator("[data-testid=plan-progress]").inner_text() == "0/14"
    check_step(page, "capture 0/14")

    # the PLC plays the plan; the operator only watches
    sid = page.evaluate("S.sessionId")
    plc = PlcPlayer(plc_server.url, sid, timeout_s=400)
    plc.start()
    seen = set()
    while plc.is_alive():
        if page.locator("[data-testid=plan-progress]").count():
            seen.add(page.locator("[data-testid=plan-progress]").inner_text())
            check_step(page, f"capture {sorted(seen)[-1]}")
            if "7/14" in seen and not (shots / f"22-capture-plan-{tag}.png").exists():
                page.wait_for_selector("[data-testid=station-result]", timeout=TIMEOUT_MS)
                save(page, shots, f"22-capture-plan-{tag}", True)
        time.sleep(0.3)
    plc.join()
    assert plc.error is None, plc.error
    assert len(plc.captured) == 14 and plc.captured[:3] == ["P0", "PX", "PY"]
    assert len(seen) >= 5, seen  # the operator saw the progress move
    wait_step(page, "solve")  # the plan done, the wizard opened the solve step by itself
    s = api(plc_server.url, f"/sessions/{sid}")
    assert len([x for x in s["stations"] if not x["stale"]]) == 14

    check_step(page, "solve")
    press_next(page, "solve")
    page.wait_for_selector("[data-testid=solve-verdict]", timeout=TIMEOUT_MS)
    verdict = page.locator("[data-testid=solve-verdict]")
    assert "mm" in verdict.inner_text()
    assert verdict.get_attribute("data-verdict") in ("pass", "warn")
    head = page.locator("#panel > p").first.inner_text().lower()
    assert "rms" not in head
    check_step(page, "solved")
    save(page, shots, f"23-solve-{tag}", docs)
    press_next(page, "goto-vtouch")
    wait_step(page, "vtouch")
    for c in "ABCD":
        check_step(page, f"verification touch {c}")
        press_next(page, f"touch-{c}")
        page.wait_for_selector(f".corner-btn.ok[data-corner={c}], "
                               f".corner-btn.warn[data-corner={c}]", timeout=SLOW_MS)
    press_next(page, "goto-vcapture")
    wait_step(page, "vcapture")
    for v in ("V1", "V2", "V3", "V4"):
        check_step(page, f"verification capture {v}")
        press_next(page, f"capture-{v}")
        if v == "V3":
            save(page, shots, f"24-vcapture-{tag}", docs)
    wait_step(page, "verify")  # after the fourth, the verify step opens by itself
    check_step(page, "verify")
    press_next(page, "verify")
    page.wait_for_selector("[data-testid=verdict]")
    check_step(page, "verified")
    save(page, shots, f"25-verify-{tag}", docs)
    press_next(page, "goto-accept")
    wait_step(page, "accept")
    check_step(page, "accept")
    assert page.locator("#accepted_by").input_value() == "Li Wei"
    press_next(page, "accept")
    page.wait_for_selector("[data-testid=accepted]")
    check_step(page, "accepted")
    save(page, shots, f"26-accepted-{tag}", docs)
    assert next_action(page) == "new-session"


def prepared_session(base: str) -> str:
    """A verified session through the API: 3 of the 14 plan stations, 2 verification stations."""
    sid = api(base, "/sessions", {"operator": "Li Wei", "robot_id": "gantry-1"})["id"]
    for c in "ABCD":
        api_put(base, f"/sessions/{sid}/touches/{c}", {"from_robot": True})
    for _ in range(3):
        m = api(base, f"/sessions/{sid}/next_move")
        api_put(base, f"/sessions/{sid}/stations/{m['station']}",
                {"capture": True, "tcp": m["tcp"]})
    api(base, f"/sessions/{sid}/solve", {})
    for c in "ABCD":
        api_put(base, f"/sessions/{sid}/verification/touches/{c}", {"from_robot": True})
    centre = api(base, "/sim")["suggested_tcp"]
    for i, d in enumerate(([-20, -10, 0], [15, 10, 60])):
        tcp = [a + b for a, b in zip(centre, d, strict=True)]
        api_put(base, f"/sessions/{sid}/verification/stations/V{i + 1}",
                {"capture": True, "tcp": tcp})
    r = api(base, f"/sessions/{sid}/verify", {})
    assert r["state"] == "verified", r["state"]
    return sid


def api_put(base, path, body):
    import json
    import urllib.request

    req = urllib.request.Request(base + "/api/v1" + path, data=json.dumps(body).encode(),
                                 method="PUT", headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


@pytest.mark.parametrize("lang,size", [("en", "1024x768"), ("zh-CN", "1024x768"),
                                       ("en", "800x600"), ("zh-CN", "1280x800")])
def test_every_step_fits_with_its_next_button(plc_server, make_page, shots, lang, size):
    sid = prepared_session(plc_server.url)
    page = page_for(make_page, lang, size)
    page.goto(f"{plc_server.url}/?session={sid}")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    for step in ("setup", "touch", "capture", "solve", "vtouch", "vcapture", "verify", "accept"):
        page.locator(f".step[data-step={step}]").click()
        wait_step(page, step)
        page.wait_for_timeout(150)
        check_step(page, f"{lang} {size} {step}")
        if step == "capture":
            assert page.locator("[data-testid=plan-progress]").inner_text() == "3/14"
        if size == "800x600":
            shot(page, shots, f"30-{step}-{lang}-{size}")
    press_next(page, "accept")
    page.wait_for_selector("[data-testid=accepted]")
    check_step(page, f"{lang} {size} accepted")
    # the history shows it as the active calibration of its pair, and fits too
    page.locator("#nav-history").click()
    page.wait_for_selector("[data-testid=active]", timeout=TIMEOUT_MS)
    assert page.locator("#history-list tbody tr").count() == 1
    bad = page.evaluate(LAYOUT_JS)
    assert not bad, bad

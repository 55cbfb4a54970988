"""The wizard on the shop floor (issue 14): the recommended plan driven by the PLC path, the one
next button always in view, nothing overflowing — at 1280×800, 1024×768 and 800×600, in English
and 简体中文. The whole plan is walked once per language (its screenshots at one size); at every
step the page is re-laid out at the three sizes and checked there, so the six combinations are
checked on the way without walking the plan six times (each resize re-draws the software-
rendered 3D view, ~1 s: the three sizes are checked once per distinct screen of the walk, the
walk's own size at every step)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from server import LiveServer
from shop_floor import (
    LAYOUT_JS,
    SIZES,
    PlcPlayer,
    api,
    check_all_sizes,
    check_step,
    next_action,
    resize,
)
from wizard import no_error, open_wizard, shot

TIMEOUT_MS = 60_000

pytestmark = pytest.mark.browser

DOC_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
SETTLE_S = 0.2
SLOW_MS = 90_000
#: the size each language walks the plan (and takes its screenshots) at
BASE_SIZE = {"en": "1280x800", "zh-CN": "800x600"}


@pytest.fixture(scope="module")
def plc_server(tmp_path_factory):
    """One server for both languages (a new session on the simulator resets the rig)."""
    srv = LiveServer(tmp_path_factory.mktemp("plc") / "data", plc_settle_s=SETTLE_S).start()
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
    # the 3D view needs a moment to draw: only for the screenshots the docs show
    p = shot(page, shots, name, viewer_wait_ms=600 if docs else 0)
    if docs:
        DOC_IMG.mkdir(exist_ok=True)
        (DOC_IMG / p.name).write_bytes(p.read_bytes())


@pytest.mark.parametrize("lang", ["en", "zh-CN"])
def test_recommended_plan_driven_by_the_plc(plc_server, make_page, shots, lang):
    size = BASE_SIZE[lang]
    page = page_for(make_page, lang, size)
    docs = lang == "en"
    tag = f"{lang}-{size}"

    def sizes(where):
        check_all_sizes(page, where, size)

    open_wizard(page, plc_server.url)
    wait_step(page, "setup")
    assert page.locator("input[name=plan][value=recommended]").is_checked()
    sizes("setup")
    # the operator is required (the server's default): the next button refuses without one
    assert page.evaluate("S.health.operator_required") is True
    page.locator("[data-next-action=create]").click()
    assert page.locator("#error-box").is_visible()
    page.fill("#operator", "Li Wei")
    page.locator("#error-close").click()
    save(page, shots, f"20-setup-{tag}", docs)
    press_next(page, "create")
    wait_step(page, "touch")
    assert stepper(page) == {"setup": "done", "touch": "current", "capture": "blocked",
                             "solve": "blocked", "vtouch": "blocked", "vcapture": "blocked",
                             "verify": "blocked", "accept": "blocked"}
    sizes("touch A")
    for c in "ABCD":
        check_step(page, f"touch {c}")
        press_next(page, f"touch-{c}")
        page.wait_for_selector(f".corner-btn.ok[data-corner={c}]", timeout=TIMEOUT_MS)
    page.wait_for_selector("[data-testid=touch-verdict]")
    assert "0.20" in page.locator("[data-testid=touch-threshold]").inner_text()
    sizes("touch done")
    save(page, shots, f"21-touch-{tag}", docs)
    press_next(page, "goto-capture")
    wait_step(page, "capture")
    page.wait_for_selector("[data-testid=plan-progress]")
    # one count: the pill and the instruction both say station 1 of 14
    assert page.locator("[data-testid=plan-progress]").inner_text() == "1/14"
    assert "1/14" in page.locator("#instruction-text").inner_text()
    page.wait_for_selector("#preview-text:not(:empty)", timeout=TIMEOUT_MS)
    page.wait_for_function("S.preview.found === 44", timeout=TIMEOUT_MS)  # the live view
    check_step(page, "capture 1/14")

    # the PLC plays the plan; the operator only watches
    sid = page.evaluate("S.sessionId")
    plc = PlcPlayer(plc_server.url, sid, timeout_s=400, hold_after=8)  # held for the shot
    plc.start()
    seen, previews = set(), set()
    shot_taken = False
    while plc.is_alive():
        # the pill and the instruction read in one go (a render may come between two reads)
        pill, instr = page.evaluate(
            "() => [(document.querySelector('[data-testid=plan-progress]') || {}).textContent,"
            " document.querySelector('#instruction-text').textContent]")
        previews.add(page.evaluate("JSON.stringify(S.preview.tcp)"))
        if pill:
            if pill not in seen:
                seen.add(pill)
                assert pill in instr, (pill, instr)  # one count on the screen
                check_step(page, f"capture {pill}")
                nows = page.locator(".step[data-status=current]").all()
                assert len(nows) == 1, [n.get_attribute("data-step") for n in nows]
            if int(pill.split("/")[0]) >= 8 and not shot_taken:  # a fast walk may skip 8
                shot_taken = True
                page.wait_for_selector("[data-testid=station-result]", timeout=TIMEOUT_MS)
                sizes("capture 8/14")
                save(page, shots, f"22-capture-plan-{tag}", True)
                plc.resume.set()  # (the PLC waits after 8 captures: the plan is not done yet)
        time.sleep(0.3)
    plc.join()
    assert plc.error is None, plc.error
    assert len(plc.captured) == 14 and plc.captured[:3] == ["P0", "PX", "PY"]
    assert len(seen) >= 5, seen  # the operator saw the progress move
    assert len(previews) >= 3, previews  # and the live view follow the gantry (1 Hz)
    wait_step(page, "solve")  # the plan done, the wizard opened the solve step by itself
    s = api(plc_server.url, f"/sessions/{sid}")
    assert len([x for x in s["stations"] if not x["stale"]]) == 14
    assert s["current_step"] == "solve" and "solve" in s["allowed_events"]

    check_step(page, "solve")
    press_next(page, "solve")
    page.wait_for_selector("[data-testid=solve-verdict]", timeout=TIMEOUT_MS)
    verdict = page.locator("[data-testid=solve-verdict]")
    assert "mm" in verdict.inner_text()
    assert verdict.get_attribute("data-verdict") in ("pass", "warn")
    head = page.locator("#panel > p").first.inner_text().lower()
    assert "rms" not in head
    sizes("solved")
    save(page, shots, f"23-solve-{tag}", docs)
    press_next(page, "goto-vtouch")
    wait_step(page, "vtouch")
    sizes("verification touch A")
    for c in "ABCD":
        check_step(page, f"verification touch {c}")
        press_next(page, f"touch-{c}")
        page.wait_for_selector(f".corner-btn.ok[data-corner={c}], "
                               f".corner-btn.warn[data-corner={c}]", timeout=SLOW_MS)
    press_next(page, "goto-vcapture")
    wait_step(page, "vcapture")
    sizes("verification capture V1")
    for v in ("V1", "V2", "V3", "V4"):
        check_step(page, f"verification capture {v}")
        press_next(page, f"capture-{v}")
        if v == "V3":
            save(page, shots, f"24-vcapture-{tag}", docs)
    wait_step(page, "verify")  # after the fourth, the verify step opens by itself
    check_step(page, "verify")
    press_next(page, "verify")
    page.wait_for_selector("[data-testid=verdict]")
    sizes("verified")
    save(page, shots, f"25-verify-{tag}", docs)
    press_next(page, "goto-accept")
    wait_step(page, "accept")
    sizes("accept")
    assert page.locator("#accepted_by").input_value() == "Li Wei"
    press_next(page, "accept")
    page.wait_for_selector("[data-testid=accepted]")
    assert set(stepper(page).values()) == {"done"}
    sizes("accepted")
    save(page, shots, f"26-accepted-{tag}", docs)
    assert next_action(page) == "new-session"
    # the history shows it as the active calibration of its pair, and fits too
    page.locator("#nav-history").click()
    page.wait_for_selector("[data-testid=active]", timeout=TIMEOUT_MS)
    assert page.locator("#history-list tbody tr").count() >= 1
    for w, h in SIZES.values():
        resize(page, w, h)
        bad = page.evaluate(LAYOUT_JS)
        assert not bad, bad


def stepper(page) -> dict:
    return page.evaluate("Object.fromEntries([...document.querySelectorAll('.step')]"
                         ".map((b) => [b.dataset.step, b.dataset.status]))")

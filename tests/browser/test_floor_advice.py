"""Shop-floor mistakes and what the wizard then tells the operator (zh-CN, 800×600): a corner
touched badly after P0 was captured is named on the capture step with its re-touch button,
and on the touch step the instruction names the corner the next button re-touches; a station
with the board out of view is refused with the grid's title said once; the refusal does not
follow the operator to the offline page. Screenshots: tests/artifacts/browser/floor-*.png."""

from __future__ import annotations

import json
import urllib.request

import pytest
from server import LiveServer
from shop_floor import check_step
from wizard import TIMEOUT_MS, idle, shot

pytestmark = pytest.mark.browser


def call(base: str, method: str, path: str, body=None):
    req = urllib.request.Request(base + "/api/v1" + path, method=method,
                                 data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


@pytest.fixture
def live_server(tmp_path):
    srv = LiveServer(tmp_path / "data", viewer=False).start()  # the 3D view plays no part
    yield srv
    srv.stop()


def test_bad_touch_and_board_out_of_view_advice_zh(live_server, make_page, shots):
    base = live_server.url
    s = call(base, "POST", "/sessions", {"operator": "Li Wei", "plan": "recommended"})
    sid = s["id"]
    for corner in "ABCD":
        call(base, "PUT", f"/sessions/{sid}/touches/{corner}", {"from_robot": True})
    call(base, "POST", "/sim/jog", {"tcp": call(base, "GET", "/sim")["suggested_tcp"]})
    call(base, "PUT", f"/sessions/{sid}/stations/P0", {"capture": True})
    # corner B touched again, 3 mm off, after P0 was captured
    b = call(base, "GET", f"/sessions/{sid}")["touches"]["B"]["base"]
    call(base, "PUT", f"/sessions/{sid}/touches/B", {"base": [b[0] + 3.0, b[1], b[2]]})

    page = make_page(viewport={"width": 800, "height": 600})
    page.add_init_script("localStorage.setItem('gantrycal.lang', 'zh-CN')")
    page.goto(f"{base}/?session={sid}")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    page.wait_for_selector("#panel[data-step=capture]", timeout=TIMEOUT_MS)
    note = page.locator("[data-testid=capture-bad-corner]")
    note.wait_for(timeout=TIMEOUT_MS)
    assert "角点 B 与标定板不符：请重新触碰 B。" in note.inner_text()
    assert note.locator("[data-action=retouch][data-corner=B]").count() == 1
    check_step(page, "capture with a bad corner")
    shot(page, shots, "floor-1-bad-corner-capture")
    note.locator("[data-action=retouch]").click()
    page.wait_for_selector("#panel[data-step=touch]")
    # the sentence and the button say the same: re-touch B (was: the plan's next station)
    assert page.locator("#next-btn").get_attribute("data-next-action") == "touch-B"
    assert page.locator("#instruction-text").inner_text() == "角点 B 与标定板不符：请重新触碰 B。"
    shot(page, shots, "floor-2-bad-corner-touch")

    # a station with the board out of view: refused, its image and the reason shown
    page.locator(".step[data-step=capture]").click()
    page.wait_for_selector("#panel[data-step=capture]")
    tcp = call(base, "GET", "/sim")["tcp"]
    call(base, "POST", "/sim/jog", {"tcp": [tcp[0] + 300.0, tcp[1], tcp[2]]})
    page.locator("#panel [data-action=capture]").first.click()
    idle(page)
    box = page.locator("#error-box")
    box.wait_for(timeout=TIMEOUT_MS)
    assert box.get_attribute("data-code") == "grid_not_found"
    message = page.locator("#error-message").inner_text()
    assert message.count("未找到圆点阵列") == 1, message  # the title is not said twice
    assert "移动" in page.locator("#error-hint").inner_text()  # what to do: move nearer
    page.wait_for_selector("[data-testid=failed-capture]", timeout=TIMEOUT_MS)
    shot(page, shots, "floor-3-out-of-view")
    page.locator("#nav-offline").click()
    assert box.is_hidden()  # the wizard's refusal is not the offline page's

    # the step bar at 800 px in English: "A–D" is not broken after its dash
    page.locator("#nav-wizard").click()
    page.locator("#lang-toggle").click()
    page.wait_for_function("document.documentElement.lang === 'en'", timeout=TIMEOUT_MS)
    lines = page.evaluate("""() => ['touch', 'vtouch'].map((st) => {
        const node = document.querySelector(`.step[data-step=${st}] .step-title`).firstChild;
        const i = node.textContent.indexOf('A');
        const r = document.createRange();
        r.setStart(node, i);
        r.setEnd(node, node.textContent.length);
        return new Set(Array.from(r.getClientRects()).map((x) => Math.round(x.top))).size;
    })""")
    assert lines == [1, 1], lines


def test_commands_in_sentences_read_as_quoted_words(live_server, make_page):
    """The catalog marks commands as `code` (plain text for the CLI); the page shows them
    quoted, never with backticks (was: "print the board with `gantrycal board`")."""
    page = make_page(viewport={"width": 800, "height": 600})
    page.goto(live_server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    for lang in ("en", "zh-CN"):
        text = page.evaluate("""async lang => { await I18n.set(lang);
            return I18n.say({message_code: 'corners_mirrored', params: {}}); }""", lang)
        assert "`" not in text and "“gantrycal board”" in text, (lang, text)
        colon = page.evaluate("() => I18n.colon()")
        assert colon == {"en": ": ", "zh-CN": "："}[lang]


def test_a_bad_bundles_problem_lines_use_the_pages_colon(live_server, make_page, tmp_path):
    """zh-CN: "- board.rows：…" with the full-width colon (was ": " inside Chinese text)."""
    import zipfile

    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("session.json", json.dumps({"format": "gantrycal-session", "version": 1,
                                                "board": {"cols": "x"}, "touches": 5}))
    page = make_page(viewport={"width": 1280, "height": 800})
    page.add_init_script("localStorage.setItem('gantrycal.lang', 'zh-CN')")
    page.goto(live_server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    page.click("#nav-offline")
    page.set_input_files("#bundle-file", str(bad))
    idle(page)
    page.locator("#error-box").wait_for(timeout=TIMEOUT_MS)
    lines = [ln for ln in page.locator("#error-message").inner_text().splitlines()
             if ln.startswith("- ")]
    import re

    assert lines and all(re.match(r"- [\w.\[\]]+：", ln) for ln in lines), lines
    hint = page.locator("#error-hint").inner_text()
    assert hint.startswith("处理方法："), hint  # "What to do:" with the page's colon too

"""The "numbers disagree" block: mirrored corner names on the simulated rig are named as soon
as P0 is captured, the one-click fix appears once PX/PY tell rows from columns, and applying it
lets the session solve. Screenshots: tests/artifacts/browser/mistake-*.png."""

from __future__ import annotations

import json
import urllib.request

import pytest
from wizard import capture_on_sim, create_session, idle, open_wizard, shot, touch_all_on_sim

pytestmark = pytest.mark.browser
MIRROR = {"A": "C", "B": "D", "C": "A", "D": "B"}


def call(url: str, method: str = "GET", body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method,
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=20) as r:
        return json.loads(r.read())


def test_mirrored_names_are_named_and_fixed_in_one_click(live_server, make_page, shots):
    page = make_page()
    open_wizard(page, live_server.url)
    create_session(page, plan="recommended")  # the plan's next station waits behind the fix
    touch_all_on_sim(page)
    sid = page.evaluate("localStorage.getItem('gantrycal.session')")
    api = f"{live_server.url}/api/v1/sessions/{sid}"
    # the operator's board came from another generator: each name sits on the mirrored corner
    touches = call(api)["touches"]
    for k in "ABCD":
        call(f"{api}/touches/{k}", "PUT", {"base": touches[MIRROR[k]]["base"]})
    page.reload()
    open_wizard(page, live_server.url)
    assert page.locator("#mistake-box").is_hidden()
    page.wait_for_selector("#panel[data-step=capture]")
    capture_on_sim(page, "P0")
    box = page.locator("#mistake-box")
    box.wait_for(state="visible")
    assert box.get_attribute("data-code") == "corners_mirrored"
    assert "corner names are mirrored" in page.locator("#mistake-sentence").inner_text()
    assert page.locator("#mistake-apply").count() == 0  # rows or columns: a move will tell
    shot(page, shots, "mistake-1-at-p0")
    capture_on_sim(page, "PX")
    capture_on_sim(page, "PY")
    page.wait_for_selector("#mistake-apply")
    assert "Use the corrected names" in page.locator("#mistake-apply").inner_text()
    assert "circle touched as A is the board's C" in page.locator("#mistake-sentence").inner_text()
    # the instruction says what the next button does (it applies the fix), not the plan's
    # next station
    instr = page.locator("#instruction-text").inner_text()
    assert instr.startswith("The numbers disagree") and "Use the corrected names" in instr, instr
    assert page.locator("#next-btn").get_attribute("data-next-action") == "fix-mistake"
    shot(page, shots, "mistake-2-fix-offered")
    page.locator("#mistake-apply").click()
    idle(page)
    box.wait_for(state="hidden")
    view = call(api)
    assert view["fixes_applied"][0]["code"] == "corners_mirrored"
    assert view["touches"]["A"]["base"] == touches["A"]["base"]
    assert view["consistency"]["consistent"]
    shot(page, shots, "mistake-3-fixed")
    # zh-CN: the same block in the operator's language (touch C taken on corner D)
    page.locator("#lang-toggle").click()
    # the language is stored once its sentences are loaded: wait for it before the reload
    page.wait_for_function("document.documentElement.lang === 'zh-CN'")
    idle(page)
    call(f"{api}/touches/C", "PUT", {"base": touches["D"]["base"]})
    page.reload(wait_until="domcontentloaded")
    page.wait_for_selector("#mistake-box:has-text('数据不一致')", timeout=60_000)
    assert box.get_attribute("data-code") == "touch_is_other_corner"
    assert "名为 C 的触碰点对应标定板的角点 D" in box.inner_text()
    shot(page, shots, "mistake-4-zh")

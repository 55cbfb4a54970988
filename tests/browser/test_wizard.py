"""The whole wizard on the simulated rig, tapped as an operator would, to an accepted
calibration; screenshots of every step go to tests/artifacts/browser/."""

from __future__ import annotations

import json
import re
import urllib.request

import pytest
from wizard import (
    capture_on_sim,
    continue_to,
    create_session,
    idle,
    no_error,
    open_wizard,
    shot,
    shown_step,
    tap,
    touch_all_on_sim,
)

pytestmark = pytest.mark.browser


def get_json(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def test_sim_flow_to_accepted_calibration(live_server, make_page, shots, recorder):
    page = make_page()
    open_wizard(page, live_server.url)
    assert page.locator("#sim-badge").is_visible()
    assert "set-up" in page.locator("#instruction-text").inner_text().lower()
    shot(page, shots, "01-setup")
    check_board_download(page)

    create_session(page)
    # the step bar as the server decides it: set up done, touch current, the rest blocked
    assert page.locator(".step[data-step=setup]").get_attribute("data-status") == "done"
    assert page.locator(".step[data-step=touch]").get_attribute("data-status") == "current"
    assert page.locator(".step[data-step=solve]").get_attribute("data-status") == "blocked"
    assert "circle A" in page.locator("#instruction-text").inner_text()
    assert page.locator(".corner-ring.hi[data-corner=A]").count() == 1

    for corner in "AB":
        tap(page, f"[data-action=touch-sim][data-corner={corner}]")
        no_error(page)
    # the geometry check appears as soon as two corners exist
    page.wait_for_selector("table.checks tbody tr")
    assert "circle C" in page.locator("#instruction-text").inner_text()
    shot(page, shots, "02-touch")
    for corner in "CD":
        tap(page, f"[data-action=touch-sim][data-corner={corner}]")
        no_error(page)
    assert page.locator("table.checks tbody tr").count() == 4
    assert page.locator(".step[data-step=touch]").get_attribute("data-status") == "done"
    continue_to(page, "capture")

    capture_on_sim(page, "P0")
    assert page.locator("[data-testid=circles]").inner_text() == "44/44"
    shot(page, shots, "03-capture-P0")
    capture_on_sim(page, "PX")
    capture_on_sim(page, "PY")
    assert page.locator(".step[data-step=capture]").get_attribute("data-status") == "done"
    continue_to(page, "solve")
    # defaults preselected
    assert page.locator("input[name=method][value=lsq]").is_checked()
    assert page.locator("input[name=lift][value=plane]").is_checked()
    tap(page, "[data-action=solve]")
    no_error(page)
    page.wait_for_selector("[data-testid=matrix]")
    assert "ZYX" in page.locator("#panel").inner_text()
    assert page.locator(".step[data-step=solve]").get_attribute("data-status") == "done"
    shot(page, shots, "04-solve")
    check_zh_solve(page, shots)

    continue_to(page, "vtouch")
    touch_all_on_sim(page, "vtouch")
    shot(page, shots, "05-verification-touch")
    continue_to(page, "vcapture")
    for name in ("V1", "V2", "V3", "V4"):
        capture_on_sim(page, name)
    shot(page, shots, "06-verification-capture")
    continue_to(page, "verify")
    tap(page, "[data-action=verify]")
    no_error(page)
    verdict = page.locator("[data-testid=verdict]")
    verdict.wait_for()
    assert "PASS" in verdict.inner_text()
    assert page.locator("[data-testid=chart] rect.bar-ok").count() == 16
    assert page.locator("[data-testid=chart] .tol-line").count() == 1
    shot(page, shots, "07-verify")

    continue_to(page, "accept")
    page.fill("#cal_name", "gantry-1 line 3")
    tap(page, "[data-action=accept]")
    no_error(page)
    page.wait_for_selector("[data-testid=accepted]")
    assert page.locator(".step.done").count() == 8
    shot(page, shots, "08-accepted")

    sid = page.evaluate("S.sessionId")
    s = get_json(f"{live_server.url}/api/v1/sessions/{sid}")
    assert s["state"] == "accepted"
    active = get_json(f"{live_server.url}/api/v1/calibrations/active?robot_id=gantry-1"
                      "&camera_id=cam-1")
    assert active["name"] == "gantry-1 line 3"
    # the bundle download link serves a zip
    href = page.locator("[data-testid=bundle-link]").get_attribute("href")
    with urllib.request.urlopen(live_server.url + href, timeout=20) as r:
        assert r.read(2) == b"PK"
    for fmt in ("json", "csv", "ros2"):
        href = page.locator(f"[data-testid=export-{fmt}]").get_attribute("href")
        with urllib.request.urlopen(live_server.url + href, timeout=20) as r:
            assert r.status == 200 and r.read()
    assert shown_step(page) == "accept"
    idle(page)
    assert any("/viser" in u and u.startswith("ws://127.0.0.1") for u in recorder.urls)


def check_board_download(page) -> None:
    """The set-up step offers the printable board for the board typed in, as PDF and SVG."""
    page.locator("details.card:has(#board_spacing) > summary").click()
    page.fill("#board_spacing", "15")
    page.select_option("#board_paper", "A3")
    with page.expect_download() as dl:
        page.locator("[data-testid=board-pdf]").click()
    download = dl.value
    assert download.suggested_filename.endswith(".pdf")
    assert "15" in download.suggested_filename and "A3" in download.suggested_filename
    with open(download.path(), "rb") as f:
        assert f.read(5) == b"%PDF-"
    with page.expect_download() as dl:
        page.locator("[data-testid=board-svg]").click()
    with open(dl.value.path(), "rb") as f:
        head = f.read(400).decode("utf-8", "replace")
    assert "<svg" in head
    href = page.locator("[data-testid=board-svg]").get_attribute("href")
    assert "spacing_mm=15" in href and "paper=A3" in href and "cols=4" in href
    page.fill("#board_spacing", "12")  # back to the rig's board for the session
    page.locator("details.card:has(#board_spacing) > summary").click()


# three or more ASCII words in a row (numbers, units such as "mm"/"ppm" and ids such as "P0" or
# "(4, 1)" never make one): an English sentence left in the Chinese UI
ENGLISH_RUN = re.compile(r"[A-Za-z]+(?:[ ,;:'’()\-]+[A-Za-z]+){2,}")


def check_zh_solve(page, shots) -> None:
    """In 中文 the solve diagnostics (server sentences) and the instruction are all Chinese."""
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'zh-CN'")
    page.wait_for_selector("[data-testid=matrix]")
    diags = page.locator("ul.diags li")
    assert diags.count() >= 5
    for text in [*diags.all_inner_texts(), page.locator("#instruction-text").inner_text()]:
        runs = ENGLISH_RUN.findall(text)
        assert not runs, f"English left in the Chinese UI: {runs} in {text!r}"
        assert re.search(r"[\u4e00-\u9fff]", text), text
    page.locator("ul.diags").scroll_into_view_if_needed()
    shot(page, shots, "16-zh-solve", viewer_wait_ms=1500)
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'en'")
    page.wait_for_selector("[data-testid=matrix]")

"""Defects an integrator's walkthrough found, kept fixed: the top bar and the WARN verdict stay
on one line with a long session tag, in 中文 too; a refused bundle's disagreements are said in
the operator's language, with where to fix it."""

from __future__ import annotations

import json
import re
import urllib.request
from dataclasses import replace
from pathlib import Path

import httpx
import pytest
from server import LiveServer
from shop_floor import check_all_sizes, check_step
from wizard import TIMEOUT_MS, idle, shot

pytestmark = pytest.mark.browser
ENGLISH_RUN = re.compile(r"[A-Za-z]+(?:[ ,;:'’()\-]+[A-Za-z]+){2,}")
MIRROR = {"A": "C", "B": "D", "C": "A", "D": "B"}
HARD = Path(__file__).resolve().parents[2] / "sample_sessions" / "hard"

# how many lines the text of each matching element takes (distinct line tops of its text)
LINES_JS = """(sel) => [...document.querySelectorAll(sel)].map((el) => {
  const r = document.createRange(); r.selectNodeContents(el);
  const tops = [...r.getClientRects()].map((x) => Math.round(x.top));
  return [el.textContent.trim(), new Set(tops).size];
})"""


@pytest.fixture(scope="module")
def bundles(tmp_path_factory) -> dict[str, Path]:
    """The hard 3-station sample (its solve is a WARN, with noise findings) with long robot and
    camera ids, and the same with the corner names mirrored."""
    from calib_core.formats import bundle_to_zip_bytes, read_bundle
    from calib_core.simulate import RigConfig, simulate_session

    if (HARD / "session.json").is_file():
        session = read_bundle(HARD)
    else:  # the sample's recipe (scripts/make_samples.py)
        session, _ = simulate_session(13, verification=False, config=RigConfig(
            depth_noise_mm=0.015, image_noise=6.0, robot_repeatability_mm=0.02,
            touch_noise_mm=0.04, hole_fraction=0.08))
    meta = {**(session.meta or {}), "robot_id": "line-3-gantry-left-upper",
            "camera_id": "structured-light-cam-0042", "operator": "QA"}
    session = replace(session, meta=meta)
    out = tmp_path_factory.mktemp("integrator")
    paths = {"plain": out / "plain.zip", "mirrored": out / "mirrored.zip"}
    paths["plain"].write_bytes(bundle_to_zip_bytes(session))
    mirrored = replace(session, touches=[replace(t, corner=MIRROR[t.corner])
                                         for t in session.touches])
    paths["mirrored"].write_bytes(bundle_to_zip_bytes(mirrored))
    return paths


def test_one_line_header_and_verdict_and_a_translated_refusal(live_server, make_page, shots,
                                                              bundles):
    req = urllib.request.Request(f"{live_server.url}/api/v1/bundles?filename=plain.zip",
                                 data=bundles["plain"].read_bytes(), method="POST",
                                 headers={"content-type": "application/zip"})
    with urllib.request.urlopen(req, timeout=120) as r:
        sid = json.loads(r.read())["id"]
    page = make_page()
    page.goto(f"{live_server.url}/?session={sid}")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    assert page.evaluate("S.session.id") == sid  # loaded before the page says it is ready
    page.click(".step[data-step=solve]")
    page.wait_for_selector("#panel[data-step=solve] [data-testid=solve-verdict][data-verdict=warn]",
                           timeout=TIMEOUT_MS)
    assert "line-3-gantry" in page.locator("#session-tag").inner_text()
    for lang in ("en", "zh-CN"):
        if lang == "zh-CN":
            page.click("#lang-toggle")
            page.wait_for_function("document.documentElement.lang === 'zh-CN'")
            page.wait_for_selector("[data-testid=solve-verdict]")
        lines = page.evaluate(LINES_JS, ".topbar .nav-btn, "
                              "[data-testid=solve-verdict] .verdict-word")
        assert len(lines) == 6 and all(n == 1 for _, n in lines), (lang, lines)
        check_step(page, f"solve ({lang})")
    check_all_sizes(page, "solve (zh-CN, long session tag)", "1280x800")
    # the verdict points at the findings where they are: below it
    assert "下方" in page.locator("[data-testid=solve-verdict]").inner_text()
    shot(page, shots, "30-zh-warn-long-session-tag")

    page.click("#nav-offline")
    page.set_input_files("#bundle-file", str(bundles["mirrored"]))
    box = page.locator("#error-box")
    box.wait_for(state="visible", timeout=TIMEOUT_MS)
    idle(page)
    assert box.get_attribute("data-code") == "inconsistent_data"
    message = page.locator("#error-message").inner_text()
    assert message.count("\n- ") == 3, message  # the three largest disagreements
    runs = [r for r in ENGLISH_RUN.findall(message) if "gantrycal board" not in r]
    assert not runs, f"English left in the Chinese refusal: {runs} in {message!r}"
    hint = page.locator("#error-hint").inner_text()
    assert "未被保存" in hint and "--apply-fix" in hint, hint
    shot(page, shots, "31-zh-refused-mirrored-bundle")


def test_with_an_upload_source_the_next_sentence_asks_for_the_upload(make_page, tmp_path):
    """No camera to trigger: the plan's next station is not 'captured by itself', it is
    uploaded (the sentence the PLC-driven plan shows would leave the operator waiting)."""
    nominal = HARD.parent / "nominal"
    if not (nominal / "session.json").is_file():
        pytest.skip("sample_sessions/nominal is absent (python scripts/make_samples.py)")
    doc = json.loads((nominal / "session.json").read_text())
    srv = LiveServer(tmp_path / "data", source="upload").start()
    try:
        api = f"{srv.url}/api/v1"
        with httpx.Client(timeout=60) as c:
            sid = c.post(f"{api}/sessions", json={"operator": "QA", "plan": "paper",
                                                  "board": doc["board"]}).json()["id"]
            for t in doc["calibration"]["touches"]:
                assert c.put(f"{api}/sessions/{sid}/touches/{t['corner']}",
                             json={"base": t["base"]}).status_code == 200
            p0 = doc["calibration"]["stations"][0]
            r = c.put(f"{api}/sessions/{sid}/stations/P0", data={"tcp": str(p0["tcp"])},
                      files={"image": ("P0.png", (nominal / p0["image"]).read_bytes()),
                             "cloud": ("P0.npz", (nominal / p0["cloud"]).read_bytes())})
            assert r.status_code == 200, r.text
        page = make_page()
        page.goto(f"{srv.url}/?session={sid}")
        page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
        page.wait_for_function("() => S.plan && S.plan.station === 'PX'", polling=100)
        text = page.locator("#instruction-text").inner_text()
        assert "Station PX (2/3)" in text and "upload its image and cloud" in text, text
        assert "by itself" not in text
    finally:
        srv.stop()

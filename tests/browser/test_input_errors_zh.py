"""A core input-check error in the 中文 UI: the server's sentence code rendered in Chinese."""

from __future__ import annotations

import json
import urllib.request

import numpy as np
import pytest
from wizard import continue_to, create_session, open_wizard, shot, tap, touch_all_on_sim

from calib_core.formats import write_npy
from calib_core.formats.images import encode_png

pytestmark = pytest.mark.browser


def get_json(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def test_mismatched_image_and_cloud_in_chinese(live_server, make_page, shots, tmp_path):
    page = make_page()
    open_wizard(page, live_server.url)
    page.click("#lang-toggle")
    page.wait_for_function("document.documentElement.lang === 'zh-CN'")
    create_session(page)
    touch_all_on_sim(page)
    sid = page.evaluate("S.sessionId")
    before = get_json(f"{live_server.url}/api/v1/sessions/{sid}")

    # image 728×544, cloud 728×500: a valid cloud of another capture
    continue_to(page, "capture")
    page.locator("details.upload summary").click()
    img = tmp_path / "P0.png"
    img.write_bytes(encode_png(np.full((544, 728), 128, np.uint8)))
    xyz = np.zeros((500, 728, 3), np.float32)
    xyz[..., 0], xyz[..., 1] = np.meshgrid(np.arange(728.0), np.arange(500.0))
    xyz[..., 2] = 450.0
    cloud = tmp_path / "P0.npy"
    cloud.write_bytes(write_npy(xyz))
    page.set_input_files("#station-files", [str(img), str(cloud)])
    page.wait_for_selector("[data-action=upload-station]:not([disabled])")
    tap(page, "[data-action=upload-station]")

    box = page.locator("#error-box")
    assert box.is_visible()
    assert box.get_attribute("data-code") == "invalid_input"
    message = page.locator("#error-message").inner_text()
    hint = page.locator("#error-hint").inner_text()
    assert "P0.npy：点云为 728×500，但图像为 728×544（宽×高）" in message, message
    assert "图像和有序点云必须来自同一次采集，逐像素对应" in hint, hint
    assert "the cloud is" not in message and "must come from" not in hint
    shot(page, shots, "14-zh-size-mismatch-error")

    # nothing lost: the chosen files are still there, the session is unchanged
    assert "P0.npy" in page.locator(".drop-files").inner_text()
    after = get_json(f"{live_server.url}/api/v1/sessions/{sid}")
    assert after["revision"] == before["revision"]
    assert sorted(after["touches"]) == ["A", "B", "C", "D"]
    assert not after.get("stations")
    assert page.evaluate("S.sessionId") == sid

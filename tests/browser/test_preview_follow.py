"""The live camera view follows the gantry on its TCP pushes, not on a timer: with the idle
poll switched off, a push (the PLC's POST /robot/tcp) still brings the frame drawn at the new
TCP, also a push that comes while a frame is on its way; standing still, nothing is asked."""

from __future__ import annotations

import pytest
from server import LiveServer
from shop_floor import api
from wizard import TIMEOUT_MS

pytestmark = pytest.mark.browser

SHOWN = "(t) => S.preview.tcp && S.preview.tcp.every((x, i) => Math.abs(x - t[i]) < 1e-3)"
REQUESTS = ("() => performance.getEntriesByType('resource')"
            ".filter((e) => e.name.includes('/camera/preview.jpg')).length")


@pytest.fixture
def live_server(tmp_path):
    srv = LiveServer(tmp_path / "data", viewer=False).start()  # the 3D view plays no part
    yield srv
    srv.stop()


def test_preview_follows_tcp_pushes_without_the_timer(live_server, make_page):
    s = api(live_server.url, "/sessions", {"operator": "Li Wei", "plan": "recommended"})
    for corner in "ABCD":
        req = f"/sessions/{s['id']}/touches/{corner}"
        s = api_put(live_server.url, req, {"from_robot": True})
    page = make_page()
    page.goto(f"{live_server.url}/?session={s['id']}")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
    page.wait_for_selector("#panel[data-step=capture]", timeout=TIMEOUT_MS)
    page.wait_for_function("S.preview.tcp !== null", timeout=TIMEOUT_MS)
    page.evaluate("S.preview.idleMs = 600000")  # no idle poll: only a move can ask again
    start = api(live_server.url, "/sim")["suggested_tcp"]
    here = [start[0], start[1], start[2] + 7.0]  # 7 mm above the plan: nothing is captured
    for k in range(2):
        a = [here[0] + 5.0 * (k + 1), here[1], here[2]]
        b = [a[0], a[1] + 5.0, a[2]]
        api(live_server.url, "/robot/tcp", {"tcp": a})
        api(live_server.url, "/robot/tcp", {"tcp": b})  # while a's frame may be on its way
        page.wait_for_function(SHOWN, arg=b, timeout=TIMEOUT_MS)
        assert f"{b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}" in page.locator("#preview-text").inner_text()
    # the last push may have come while b's frame was on its way: one more request (a 304)
    page.wait_for_function("!S.preview.inflight && !S.preview.moved", timeout=TIMEOUT_MS)
    n = page.evaluate(REQUESTS)
    page.wait_for_timeout(1500)  # standing still: no request
    assert page.evaluate(REQUESTS) == n


def api_put(base, path, body):
    import json
    import urllib.request

    req = urllib.request.Request(base + "/api/v1" + path, data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"}, method="PUT")
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())

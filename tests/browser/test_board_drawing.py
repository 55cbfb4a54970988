"""The touch step's board drawing is the server's board geometry (session view
``board_geometry``, calib_core.board): every circle where the server puts it (x right, y up on
the printed face), each corner ring and letter on the circle the server names — for a 5×9
board typed into the set-up form and a light-on-dark 6×4 board created over the API."""

from __future__ import annotations

import json
import urllib.request

import numpy as np
import pytest
from wizard import create_session, open_wizard, shot

pytestmark = pytest.mark.browser

# screen centres (CSS px) of the drawing's circles, corner rings and letters
DRAWN = """() => {
  const c = (el) => {
    const r = el.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; };
  const svg = document.querySelector('.board-box svg.board-svg');
  const all = (sel, key) => Object.fromEntries(
    [...svg.querySelectorAll(sel)].map((e) => [e.dataset[key], c(e)]));
  return {
    dots: [...svg.querySelectorAll('.board-dot')].map((e) => [Number(e.dataset.index), ...c(e)]),
    rings: all('.corner-ring', 'corner'),
    labels: all('[data-corner-label]', 'cornerLabel'),
    sheet: svg.querySelector('.board-sheet').getAttribute('class'),
    dotClass: svg.querySelector('.board-dot').getAttribute('class'),
  };
}"""


def _served(url: str, sid: str) -> dict:
    with urllib.request.urlopen(f"{url}/api/v1/sessions/{sid}") as r:
        return json.loads(r.read())["board_geometry"]


def _check_drawing(page, g: dict) -> None:
    d = page.evaluate(DRAWN)
    mm = np.array(g["centres_mm"])
    dots = np.array(sorted(d["dots"]))
    assert dots[:, 0].tolist() == list(range(len(mm)))  # one circle per served centre
    px = dots[:, 1:]
    # screen = offset + k·(x, −y): one scale, x right, y up (seen from the printed face)
    A = np.c_[mm[:, 0], -mm[:, 1]]
    X = np.zeros((2 * len(A), 3))
    X[0::2, 0], X[1::2, 1], X[:, 2] = 1.0, 1.0, A.ravel()
    *off, k = np.linalg.lstsq(X, px.ravel(), rcond=None)[0]
    assert k > 0.5  # px per mm: a readable drawing
    assert np.abs(off + k * A - px).max() < 0.5, "circles not where the server puts them"
    ys = np.unique(np.round(px[:, 1], 1))
    pitch = np.diff(ys).min()  # px between neighbouring rows
    for c in g["corners"]:
        ring = np.array(d["rings"][c["name"]])
        np.testing.assert_allclose(ring, px[c["index"]], atol=0.5, err_msg=c["name"])
        label = np.array(d["labels"][c["name"]])
        assert abs(label[1] - ring[1]) < 0.3 * pitch, c["name"]  # beside its circle's row
        left = c["centre_mm"][0] < np.mean(mm[:, 0])
        assert (label[0] < px[:, 0].min()) if left else (label[0] > px[:, 0].max()), c["name"]
    # as the printed sheet shows it: A bottom left, B bottom right, C top left, D top right
    r = {k: np.array(v) for k, v in d["rings"].items()}
    assert r["A"][0] < r["B"][0] and r["C"][0] < r["D"][0]
    assert r["A"][1] > r["C"][1] and r["B"][1] > r["D"][1]
    dark = g["polarity"] == "dark_on_light"
    assert ("inverse" in d["sheet"]) != dark and ("inverse" in d["dotClass"]) != dark


def test_the_board_drawing_is_the_servers_geometry(live_server, make_page, shots):
    page = make_page()
    page.route("**/viser/**", lambda route: route.fulfill(status=200, body="",
                                                          content_type="text/html"))
    open_wizard(page, live_server.url)
    page.locator("details:has(#board_cols)").evaluate("d => { d.open = true; }")
    page.fill("#board_cols", "5")
    page.fill("#board_rows", "9")
    create_session(page)
    sid = page.evaluate("S.session.id")
    g = _served(live_server.url, sid)
    assert (len(g["centres_mm"]), g["corners"][3]["index"]) == (45, 44)
    _check_drawing(page, g)
    shot(page, shots, "board-5x9-touch")

    # a custom light-on-dark board with an even row count (C, D on the shifted row)
    body = {"board": {"cols": 6, "rows": 4, "spacing_mm": 8.0, "diameter_mm": 5.0,
                      "polarity": "light_on_dark"}, "operator": "ada"}
    req = urllib.request.Request(f"{live_server.url}/api/v1/sessions", method="POST",
                                 data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req) as r:
        sid2 = json.loads(r.read())["id"]
    page.goto(f"{live_server.url}/?session={sid2}")
    page.wait_for_selector("body[data-ready='1'] #panel[data-step=touch] .board-svg")
    g2 = _served(live_server.url, sid2)
    assert g2["corners"][2]["centre_mm"] == [8.0, 24.0]  # C = (row 3, col 0): x = 1·spacing
    _check_drawing(page, g2)
    shot(page, shots, "board-6x4-light-touch")

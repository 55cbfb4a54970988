"""Shop-floor checks shared by the browser tests: the next button in view, nothing overflowing,
and a PLC played by a script (GET next_move → POST robot/tcp → wait for the capture)."""

from __future__ import annotations

import json
import threading
import time
import urllib.request
from pathlib import Path

SIZES = {"1280x800": (1280, 800), "1024x768": (1024, 768), "800x600": (800, 600)}

# every visible element inside the viewport horizontally; no page-level horizontal scroll; no
# text cut by its own box (overflow hidden + wider content), except deliberate ellipses
_JS = (Path(__file__).with_name("layout_checks.js")).read_text(encoding="utf-8")
LAYOUT_JS = _JS.split("// LAYOUT\n")[1].split("// NEXT\n")[0]
NEXT_JS = _JS.split("// NEXT\n")[1]


def check_step(page, where: str) -> None:
    """The step on screen: its next button is in the viewport, nothing overflows."""
    problem = page.evaluate(NEXT_JS)
    assert not problem, f"{where}: {problem}"
    bad = page.evaluate(LAYOUT_JS)
    assert not bad, f"{where}: {bad}"


def check_all_sizes(page, where: str, back_to: str) -> None:
    """:func:`check_step` at 1280×800, 1024×768 and 800×600 (the page re-laid out at each),
    then back at ``back_to``: one walk of the plan checks every size."""
    for size, (w, h) in SIZES.items():
        resize(page, w, h)
        check_step(page, f"{where} at {size}")
    resize(page, *SIZES[back_to])


def resize(page, w: int, h: int) -> None:
    # reading the layout (the checks do) lays the page out at the new size: no frame to wait
    # for (animation frames can stall for seconds while the software-rendered 3D view draws)
    page.set_viewport_size({"width": w, "height": h})
    got = page.evaluate("() => [innerWidth, innerHeight]")
    assert got == [w, h], f"the page is {got[0]}×{got[1]} after resizing to {w}×{h}"


def next_action(page) -> str:
    return page.locator("[data-next-action]").get_attribute("data-next-action")


def api(base: str, path: str, body=None):
    req = urllib.request.Request(
        base + "/api/v1" + path, data=None if body is None else json.dumps(body).encode(),
        headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


class PlcPlayer(threading.Thread):
    """Plays the PLC against the server: ask next_move, push its TCP, wait for the capture."""

    def __init__(self, base: str, session_id: str, timeout_s: float = 120.0,
                 hold_after: int | None = None) -> None:
        super().__init__(daemon=True)
        self.base, self.sid, self.timeout_s = base, session_id, timeout_s
        self.captured: list[str] = []
        self.error: str | None = None
        #: after ``hold_after`` captures the PLC waits for ``resume`` (a screenshot of the plan
        #: half done, however fast the walk is against a loaded test machine)
        self.hold_after = hold_after
        self.resume = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        try:
            m = api(self.base, f"/sessions/{self.sid}/next_move")
            while not m.get("done"):
                if m.get("last_error"):
                    raise AssertionError(f"capture refused: {m['last_error']}")
                name = m["station"]
                api(self.base, "/robot/tcp", {"tcp": m["tcp"], "robot_id": m["robot_id"]})
                while True:
                    time.sleep(0.1)
                    if time.monotonic() - t0 > self.timeout_s:
                        raise AssertionError(f"timed out at {name}")
                    m = api(self.base, f"/sessions/{self.sid}/next_move")
                    if m.get("done") or m["station"] != name or m.get("last_error"):
                        break
                if not m.get("last_error"):
                    self.captured.append(name)
                    if len(self.captured) == self.hold_after:
                        self.resume.wait(self.timeout_s)
        except Exception as e:  # reported by the test
            self.error = repr(e)

"""Browser fixtures: Debian chromium driven by Playwright over the real app (create_app).

Every test's page records every request (pages, the viser iframe, websockets); the
``page`` fixture fails the test if one went anywhere but 127.0.0.1.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from urllib.parse import urlparse

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from server import LiveServer  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}
SHOTS = Path(__file__).resolve().parents[1] / "artifacts" / "browser"


@pytest.fixture(scope="session")
def browser():
    if not Path(CHROMIUM).exists() and not shutil.which("chromium"):
        pytest.skip("Debian chromium is not installed (bash scripts/ensure-chromium.sh)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def live_server(tmp_path):
    srv = LiveServer(tmp_path / "data").start()
    yield srv
    srv.stop()


def is_local(url: str) -> bool:
    if url.startswith(("data:", "blob:", "about:")):
        return True
    u = urlparse(url)
    return u.hostname == "127.0.0.1"


class Recorder:
    def __init__(self) -> None:
        self.urls: list[str] = []
        self.errors: list[str] = []

    def outside(self) -> list[str]:
        return [u for u in self.urls if not is_local(u)]


@pytest.fixture
def recorder():
    return Recorder()


@pytest.fixture
def make_page(browser, recorder):
    """``make_page()`` → a 1280×800 page whose every request is recorded."""
    contexts = []

    def make(**kw):
        ctx = browser.new_context(**{"viewport": VIEWPORT, **kw})
        contexts.append(ctx)
        # anything leaving the machine would show here; block it too, so a test run never
        # depends on the network
        ctx.route(lambda url: not is_local(url), lambda route: route.abort())
        page = ctx.new_page()
        ctx.on("request", lambda r: recorder.urls.append(r.url))
        page.on("websocket", lambda ws: recorder.urls.append(ws.url))
        page.on("pageerror", lambda e: recorder.errors.append(str(e)))
        return page

    yield make
    for ctx in contexts:
        ctx.close()
    assert not recorder.outside(), f"requests left 127.0.0.1: {recorder.outside()}"
    assert not recorder.errors, f"page errors: {recorder.errors}"


@pytest.fixture(scope="session")
def shots() -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    return SHOTS

"""Operator actions on the wizard page (what a person taps), shared by the browser tests."""

from __future__ import annotations

from pathlib import Path

TIMEOUT_MS = 60_000  # generous: the panel machine (and CI) may be loaded


def open_wizard(page, url: str) -> None:
    page.goto(url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)


def idle(page) -> None:
    page.wait_for_function("!document.body.classList.contains('busy')", timeout=TIMEOUT_MS)


def tap(page, selector: str) -> None:
    page.locator(selector).first.click()
    idle(page)


def no_error(page) -> None:
    box = page.locator("#error-box")
    if box.is_visible():
        raise AssertionError(f"error shown: {box.inner_text()}")


def dismiss_viewer_notice(page) -> None:
    """Headless chromium renders WebGL in software and viser shows a notice saying so (never on
    a panel with a GPU): hide it for the screenshot."""
    for frame in page.frames:
        if frame.url.rstrip("/").endswith("/viser"):
            try:
                frame.add_style_tag(content=".mantine-Notifications-root{display:none!important}")
            except Exception:  # cosmetic only
                pass


def shot(page, shots: Path, name: str, viewer_wait_ms: int = 0) -> Path:
    if viewer_wait_ms:
        page.wait_for_timeout(viewer_wait_ms)
        dismiss_viewer_notice(page)
    path = shots / f"{name}.png"
    page.screenshot(path=str(path))
    return path


def shown_step(page) -> str:
    return page.locator("#panel").get_attribute("data-step")


def create_session(page, operator: str = "Li Wei", plan: str = "paper") -> None:
    """Set up and start; the paper's three stations by default (tapped station by station),
    the recommended plan is walked by the PLC path in test_shop_floor.py."""
    from calib_core.verify import DEFAULT_TOLERANCE_MM

    # the tolerance field shows the server's default (GET /health), not a copy of it
    page.wait_for_function("(t) => document.querySelector('#tolerance_mm').value === t",
                           arg=f"{DEFAULT_TOLERANCE_MM:g}", timeout=10_000)
    page.fill("#operator", operator)
    page.check(f"input[name=plan][value={plan}]")
    tap(page, "[data-action=create]")
    no_error(page)
    page.wait_for_selector("#panel[data-step=touch]")


def touch_all_on_sim(page, phase_step: str = "touch") -> None:
    for corner in "ABCD":
        page.locator(f"[data-action=corner][data-corner={corner}]").click()
        tap(page, f"[data-action=touch-sim][data-corner={corner}]")
        no_error(page)
        page.wait_for_selector(f".corner-btn.ok[data-corner={corner}], "
                               f".corner-btn.warn[data-corner={corner}]")
    assert shown_step(page) == phase_step


def capture_on_sim(page, name: str) -> None:
    """Select the station, jog the simulator to its target (Simulator card) and capture it by
    hand, then wait until it is recorded and the plan has moved on. (The PLC path and the next
    button are tested in test_shop_floor.py.)"""
    page.locator(f"[data-action=station][data-name={name}]").click()
    page.locator(".sim-card").evaluate("d => { d.open = true; }")
    tap(page, "[data-testid=sim-to-target]")
    no_error(page)
    tap(page, f"#panel [data-action=capture][data-name={name}]")
    no_error(page)
    page.wait_for_function(
        "n => S.session && S.session.stations.concat((S.session.verification || {}).stations"
        " || []).some((s) => s.name === n && !s.stale)", arg=name, timeout=TIMEOUT_MS)
    page.wait_for_function("n => !S.plan || S.plan.error || S.plan.done || S.plan.station !== n",
                           arg=name, timeout=TIMEOUT_MS)
    idle(page)


def continue_to(page, step: str) -> None:
    if shown_step(page) != step:
        tap(page, f"#next-btn[data-step={step}], .step[data-step={step}]")
    page.wait_for_selector(f"#panel[data-step={step}]")

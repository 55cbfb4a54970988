"""The wizard's method, lift and plan buttons are built from GET /options (the core Literals,
catalog display names), not from a list in app.js; the server's default is pre-selected."""

from __future__ import annotations

import json
from typing import get_args

import pytest
from wizard import open_wizard, shot

from calib_core import catalog
from calib_core.lift import LiftMethod
from calib_core.options import choice_label_code
from calib_core.plan import PlanKind
from calib_core.solve import Method

pytestmark = pytest.mark.browser

LITERALS = {"method": Method, "lift": LiftMethod, "plan": PlanKind}


def shown_choices(page, name: str) -> tuple[list[str], list[str], list[str]]:
    """(values, checked values, label texts) of the radio group ``name``."""
    radios = page.locator(f"input[type=radio][name={name}]")
    values = [radios.nth(i).get_attribute("value") for i in range(radios.count())]
    checked = [v for i, v in enumerate(values) if radios.nth(i).is_checked()]
    labels = page.locator(f"[data-choices={name}] label.radio span").all_inner_texts()
    return values, checked, labels


def test_setup_buttons_are_the_servers_choices(live_server, make_page, shots):
    page = make_page()
    # the 3D view is not what this test looks at: an empty frame keeps it fast
    page.route("**/viser/**", lambda route: route.fulfill(status=200, body="",
                                                          content_type="text/html"))
    open_wizard(page, live_server.url)
    for lang in ("en", "zh-CN"):
        if lang == "zh-CN":
            page.click("#lang-toggle")
            page.wait_for_function("document.documentElement.lang === 'zh-CN'")
        for name, literal in LITERALS.items():
            values, checked, labels = shown_choices(page, name)
            assert values == list(get_args(literal)), name  # as many as the Literal has
            assert checked == [get_args(literal)[0]], name  # the default pre-selected
            assert labels == [catalog.render(choice_label_code(name, v), lang=lang)
                              for v in values], (name, lang)
    page.locator("[data-choices=method]").scroll_into_view_if_needed()
    shot(page, shots, "choices-zh-setup")

    # a server offering other choices and defaults gets other buttons: nothing is mirrored
    def other_options(route):
        body = route.fetch().json()
        body["choices"]["method"]["default"] = "paper"
        body["choices"]["lift"]["choices"] = body["choices"]["lift"]["choices"][:2]
        body["choices"]["lift"]["default"] = body["choices"]["lift"]["choices"][1]["value"]
        route.fulfill(status=200, content_type="application/json", body=json.dumps(body))

    page.route("**/api/v1/options*", other_options)
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    lifts = list(get_args(LiftMethod))
    assert shown_choices(page, "method")[:2] == (list(get_args(Method)), ["paper"])
    assert shown_choices(page, "lift")[:2] == (lifts[:2], [lifts[1]])
    shot(page, shots, "choices-from-server")

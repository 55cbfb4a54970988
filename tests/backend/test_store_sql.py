"""backend/store_sql.py: one text per statement, rendered for sqlite3 and psycopg."""

from __future__ import annotations

import re

from backend.store_sql import POSTGRESQL, SQLITE, Statements


def _statements(sql: Statements) -> dict[str, str]:
    return {k: getattr(sql, k) for k, v in vars(Statements).items()
            if isinstance(v, str) and not k.startswith("_")}


def test_the_two_dialects_differ_only_in_placeholders_and_booleans():
    lite, pg = _statements(Statements(SQLITE)), _statements(Statements(POSTGRESQL))
    assert lite.keys() == pg.keys() and len(lite) >= 15
    for name, text in lite.items():
        assert "{" not in text and "%s" not in text, name
        assert "?" not in pg[name] and pg[name].count("%s") == text.count("?"), name
        assert not re.search(r"\b(TRUE|FALSE)\b", text) and not re.search(
            r"active=[01]|, *1,", pg[name]), name  # each dialect's own booleans
        words = lambda t: re.sub(r"%s|\?|TRUE|FALSE|1|0", "", t).replace(  # noqa: E731
            "active=", "active")
        assert words(text) == words(pg[name]), name


def test_filters_render_their_placeholders_and_the_active_condition():
    lite, pg = Statements(SQLITE), Statements(POSTGRESQL)
    assert lite.pair_where("r", None, active=True) == ("WHERE robot_id=? AND active=1", ("r",))
    assert pg.pair_where("r", "c") == ("WHERE robot_id=%s AND camera_id=%s", ("r", "c"))
    assert pg.pair_where(None, None) == ("", ())
    assert pg.by("name") == "WHERE name=%s" and lite.select_audit("").endswith("LIMIT ?")

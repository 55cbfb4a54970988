"""The report's PDF is dated by the given time, not by when Chromium printed it."""

from __future__ import annotations

import re
from datetime import UTC, datetime

from calib_core.report import pdf_dated, stable_node_ids

PRINTED = (b"%PDF-1.4\n1 0 obj\n<</Creator (Mozilla/5.0)\n/Producer (Skia/PDF m156)\n"
           b"/CreationDate (D:20261215054147+00'00')\n/ModDate (D:20261215054147+01'00')>>\n"
           b"endobj\nxref\n")


def test_both_info_dates_take_the_given_time_and_keep_every_offset():
    when = datetime(2026, 12, 1, 8, 30, 5, tzinfo=UTC)
    out = pdf_dated(PRINTED, when)
    assert len(out) == len(PRINTED)  # the xref table's byte offsets stay right
    assert re.findall(rb"/(?:CreationDate|ModDate) \(([^)]*)\)", out) == [
        b"D:20261201083005+00'00'"] * 2
    assert out.replace(b"20261201083005", b"20261215054147").replace(
        b"+00'00')>>", b"+01'00')>>") == PRINTED  # nothing else changed
    assert pdf_dated(PRINTED, None) == PRINTED


def test_table_node_ids_are_numbered_by_appearance():
    one = b"/ID (node00000016)>> /Headers [(node00000016)] /ID (node00000019)"
    two = b"/ID (node00000017)>> /Headers [(node00000017)] /ID (node00000020)"
    assert stable_node_ids(one) == stable_node_ids(two) == (
        b"/ID (node00000001)>> /Headers [(node00000001)] /ID (node00000002)")

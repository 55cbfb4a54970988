"""Write tests/core/signs_reference.json: what the move-sign check says on fixed inputs.

Written by the per-station-refit ``check_move_signs`` (calib_core/systematics.py at 7a44b5c,
before it was made linear), so the fast check must name the same stations with the same
sentences. Regenerate only for a change meant to alter results, and say so in the commit:
``python tests/core/make_signs_reference.py``.

Per case of :func:`tests.core.move_signs_cases.cases`: the inputs' sha256, the check's outcome
(``None`` or the error's ``to_dict()``: code, message_code, params, English message and hint)
and the numbers behind it from :func:`~tests.core.move_signs_cases.refit_flipped_rms` (rms of
the displacement fit, and with each station's move reversed, mm).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from calib_core.errors import CalibError  # noqa: E402
from calib_core.systematics import check_move_signs  # noqa: E402
from tests.core.move_signs_cases import (  # noqa: E402
    cases,
    check_move_signs_refit,
    digest,
    refit_flipped_rms,
)

OUT = Path(__file__).with_name("signs_reference.json")


def outcome(fn, stations):
    """None, or the CalibError's dict (what the pipeline passes on)."""
    try:
        fn(stations)
    except CalibError as e:
        return {"error": type(e).__name__, **e.to_dict()}
    return None


def numbers(stations):
    """{"base_mm", "flipped_mm"} of the refit, or {"error": code} when the base fit raises."""
    try:
        base, per = refit_flipped_rms(stations)
    except CalibError as e:
        return {"error": e.message_code}

    def num(v):
        return v if isinstance(v, str) or math.isfinite(v) else repr(v)

    return {"base_mm": num(base), "flipped_mm": [num(v) for v in per]}


def main() -> None:
    out = []
    for name, st in cases():
        got = outcome(check_move_signs, st)
        assert got == outcome(check_move_signs_refit, st), name  # the copy is the method
        out.append({"name": name, "stations": len(st), "digest": digest(st), "outcome": got,
                    "numbers": numbers(st)})
        print(name, (got or {}).get("message_code"), file=sys.stderr)
    OUT.write_text(json.dumps(out, ensure_ascii=False, indent=0) + "\n")
    print(f"wrote {len(out)} cases to {OUT} ({OUT.stat().st_size // 1024} kB)")


if __name__ == "__main__":
    main()

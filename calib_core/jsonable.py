"""The one numpy → JSON conversion of the package (API bodies, exports, bundles, CLI --json)."""

from __future__ import annotations

import math
from pathlib import PurePath
from typing import Any

import numpy as np


def jsonable(v: Any) -> Any:
    """numpy arrays/scalars → Python lists/numbers, paths → str, NaN/±inf → None.

    Strict JSON has no NaN (browsers and ``json.loads(..., parse_constant=...)``-strict readers
    reject it), so a missing number is ``null`` everywhere. Dict keys become str.
    """
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, PurePath):
        return str(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v

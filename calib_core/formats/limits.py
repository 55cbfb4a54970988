"""Size limits of the readers, checked before anything large is allocated.

Every reader compares what a header *promises* (width × height, member sizes) with these
caps first, so a hostile or corrupt file cannot make the process allocate gigabytes. The
caps are module constants (defaults) and keyword arguments where a caller may need more.
"""

from __future__ import annotations

from ..errors import TooLargeError
from ..session import MAX_COORD_MM as _MAX_COORD_MM

#: Largest organized cloud or image, in pixels (a 50 MP camera is far beyond today's
#: structured-light sensors, which are 0.3–12 MP).
MAX_PIXELS = 50_000_000

#: Largest PCD/PLY header, bytes (real headers are < 1 kB).
MAX_HEADER_BYTES = 64 * 1024

#: Zip bundles: total uncompressed size, number of members, and the largest compression
#: ratio accepted for a member bigger than ``RATIO_CHECK_MIN_BYTES`` (deflate tops out
#: near 1032:1; real clouds and PNGs compress < 5:1, a mostly-NaN synthetic cloud < 200:1).
MAX_BUNDLE_BYTES = 2 * 1024**3
MAX_BUNDLE_FILES = 2000
MAX_COMPRESSION_RATIO = 250.0
RATIO_CHECK_MIN_BYTES = 1024 * 1024

#: Bundles: stations and touches per section (calibration, verification), checked in
#: session.json before any image or cloud is read. A plan uses 3–12 stations and 4 touches;
#: 100 stations of a 1.3 MP camera are ~1 GB of clouds in memory.
MAX_BUNDLE_STATIONS = 100
MAX_BUNDLE_TOUCHES = 100

#: Coordinates (touches, TCPs, cloud points), mm: defined beside check_point3
MAX_COORD_MM = _MAX_COORD_MM


def check_pixels(width: int, height: int, *, name: str, max_pixels: int = MAX_PIXELS) -> None:
    """Refuse a width × height beyond ``max_pixels`` before any allocation.

    Raises
    ------
    TooLargeError
        When ``width * height > max_pixels``; fields ``width``, ``height``, ``max_pixels``.
    """
    if width * height > max_pixels:
        raise TooLargeError(
            message_code="err_too_many_pixels",
            params={"name": name, "w": str(width), "h": str(height),
                    "n": f"{width * height:,}", "max": f"{max_pixels:,}"},
            hint_code="hint_not_a_frame",
            width=int(width),
            height=int(height),
            max_pixels=int(max_pixels),
        )

"""Printable calibration board at exact 1:1 scale: SVG and PDF from one drawing.

The sheet shows the circles where :meth:`Board.points_mm` puts them, seen from the printed
face: board x along a row to the right, board y along the rows *upwards* (z out of the sheet,
right-handed; the detector relies on this handedness, see calib_core/detect.py), so A = (row 0,
col 0) is bottom left, B = (0, cols−1) bottom right, C = (rows−1, 0) top left, D = (rows−1,
cols−1) top right. Around the board's outline (circles plus a quiet zone of one spacing): the
corner letters A–D next to their rows, an origin arrow pair (x, y), a horizontal and (when there
is room) a vertical 100 mm ruler to check the print scale in both directions, the board
parameters, and a warning when the board does not fit the paper.

Coordinates are paper millimetres, origin top left, y down. SVG: ``width``/``height`` in mm
and ``viewBox`` in mm, so one user unit is one millimetre. PDF: written by hand (a one-page PDF
1.4 with uncompressed vector operators: Bézier circles, lines, the standard Helvetica font).
Hand-written because it is exact by construction (MediaBox in points = mm·72/25.4, one ``cm``
scale to millimetres, nothing resampled or fitted), tiny, dependency-free, and its text stays
extractable; matplotlib's PDF backend would need figure/axes margins pinned to zero and still
adds its own clipping and font embedding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from html import escape
from typing import Literal

import numpy as np

from . import __version__
from .board import Board
from .errors import InvalidInputError

Paper = Literal["A4", "A3"]
Orientation = Literal["auto", "portrait", "landscape"]
PAPER_MM = {"A4": (210.0, 297.0), "A3": (297.0, 420.0)}
MARGIN_MM = 10.0
HEADER_MM = 28.0
FOOTER_MM = 22.0
PT_PER_MM = 72.0 / 25.4
# circle as 4 cubic Béziers: radial error 2.7e-4·r (2.4 µm for a 9 mm circle)
_KAPPA = 4.0 * (math.sqrt(2.0) - 1.0) / 3.0

# Helvetica / Helvetica-Bold advance widths (1/1000 em) for ASCII 32..126, from the Adobe AFMs
_HELV = [int(x) for x in (
    "278,278,355,556,556,889,667,222,333,333,389,584,278,333,278,278,556,556,556,556,556,556,"
    "556,556,556,556,278,278,584,584,584,556,1015,667,667,722,722,667,611,778,722,278,500,667,"
    "556,833,722,778,667,778,722,667,611,722,667,944,667,667,611,278,278,278,469,556,222,556,"
    "556,500,556,556,278,556,556,222,222,500,222,833,556,556,556,556,333,500,278,556,500,722,"
    "500,500,500,334,260,334,584").split(",")]
_HELV_BOLD = [int(x) for x in (
    "278,333,474,556,556,889,722,278,333,333,389,584,278,333,278,278,556,556,556,556,556,556,"
    "556,556,556,556,333,333,584,584,584,611,975,722,722,722,722,667,611,778,722,278,556,722,"
    "611,833,722,778,667,778,722,667,611,722,667,944,667,667,611,333,278,333,584,556,278,556,"
    "611,556,611,556,333,611,611,278,278,556,278,889,611,611,611,611,389,556,333,611,556,778,"
    "556,556,500,389,280,389,584").split(",")]
_EXTRA_W = {"×": 584, "°": 400, "–": 556, "Ø": 778, "·": 278, "±": 584, "—": 1000}


def text_width_mm(text: str, size_mm: float, *, bold: bool = False) -> float:
    """Advance width of ``text`` in Helvetica at ``size_mm`` (em = size)."""
    table = _HELV_BOLD if bold else _HELV
    w = 0
    for ch in text:
        o = ord(ch)
        w += table[o - 32] if 32 <= o <= 126 else _EXTRA_W.get(ch, 556)
    return w * size_mm / 1000.0


# --------------------------------------------------------------------------------------------
# the drawing: primitives in paper mm (y down)


@dataclass
class _Shape:
    kind: str  # rect | circle | line | poly | text
    args: dict


@dataclass
class BoardSheet:
    """One printable sheet. ``circles_mm`` (N, 2): circle centres on the paper (mm, y down),
    point-index order; ``warnings``: sentences (also printed on the sheet)."""

    board: Board
    paper: str
    orientation: str
    width_mm: float
    height_mm: float
    fits: bool
    origin_mm: tuple[float, float]  # board origin (circle A's centre) on the paper
    circles_mm: np.ndarray
    warnings: list[str] = field(default_factory=list)
    shapes: list[_Shape] = field(default_factory=list)

    def board_to_paper(self, xy_board) -> np.ndarray:
        """Board-frame (x, y) mm → paper (x, y) mm (y down)."""
        p = np.asarray(xy_board, float)[..., :2]
        return np.stack([self.origin_mm[0] + p[..., 0], self.origin_mm[1] - p[..., 1]], -1)

    def to_svg(self) -> str:
        return _render_svg(self)

    def to_pdf(self) -> bytes:
        return _render_pdf(self)


def _layout_need(board: Board) -> tuple[float, float, dict]:
    """Width and height (mm) of board outline plus labels and arrows, and the margins used."""
    w, h = board.extent_mm()
    q = board.quiet_zone_mm  # around the circles, inside the outline (Board.outline_mm)
    m = {"quiet": q, "left": 18.0, "right": 10.0, "bottom": 14.0, "top": 4.0}
    return w + 2 * q + m["left"] + m["right"], h + 2 * q + m["top"] + m["bottom"], m


def _choose_orientation(board: Board, paper: str, orientation: str):
    pw, ph = PAPER_MM[paper]
    need_w, need_h, _ = _layout_need(board)

    def overflow(W, H):
        aw, ah = W - 2 * MARGIN_MM, H - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM
        return max(0.0, need_w - aw) + max(0.0, need_h - ah)

    options = {"portrait": (pw, ph), "landscape": (ph, pw)}
    if orientation != "auto":
        W, H = options[orientation]
        return orientation, W, H, overflow(W, H) == 0.0
    for name in ("portrait", "landscape"):
        W, H = options[name]
        if overflow(W, H) == 0.0:
            return name, W, H, True
    name = min(options, key=lambda k: overflow(*options[k]))
    return name, *options[name], False


def _fmt_mm(v: float) -> str:
    return f"{v:g}"


def board_sheet(board: Board, *, paper: Paper = "A4",
                orientation: Orientation = "auto") -> BoardSheet:
    """Lay out ``board`` on one sheet at 1:1 scale.

    Raises
    ------
    InvalidInputError
        Unknown paper or orientation.
    """
    if paper not in PAPER_MM:
        raise InvalidInputError(message_code="err_unknown_choice",
                                params={"name": "paper", "value": repr(paper)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": ", ".join(PAPER_MM)}, field="paper")
    if orientation not in ("auto", "portrait", "landscape"):
        raise InvalidInputError(message_code="err_unknown_choice",
                                params={"name": "orientation", "value": repr(orientation)},
                                hint_code="hint_use_one_of",
                                hint_params={"choices": "auto, portrait, landscape"},
                                field="orientation")
    orient, W, H, fits = _choose_orientation(board, paper, orientation)
    need_w, need_h, m = _layout_need(board)
    bw, bh = board.extent_mm()
    r = board.diameter_mm / 2.0
    pts = board.points_mm()
    q = m["quiet"]

    # content box centred in the area between header and footer
    area_top = MARGIN_MM + HEADER_MM
    area_h = H - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM
    cx0 = (W - need_w) / 2.0
    cy0 = area_top + (area_h - need_h) / 2.0
    outline_x = cx0 + m["left"]
    outline_y = cy0 + m["top"]
    outline_w, outline_h = bw + 2 * q, bh + 2 * q
    # board (0, 0) = circle A's centre; board y up = paper y down
    ox = outline_x + q + r - float(pts[:, 0].min())
    oy = outline_y + q + r + float(pts[:, 1].max())
    sheet = BoardSheet(board, paper, orient, W, H, fits, (ox, oy), np.zeros((0, 2)))
    sheet.circles_mm = sheet.board_to_paper(pts)
    S = sheet.shapes

    def text(x, y, s, size, *, anchor="start", bold=False, fill="#000000"):
        S.append(_Shape("text", dict(x=x, y=y, text=s, size=size, anchor=anchor, bold=bold,
                                     fill=fill)))

    def line(x1, y1, x2, y2, *, width=0.25, stroke="#000000", dash=None):
        S.append(_Shape("line", dict(x1=x1, y1=y1, x2=x2, y2=y2, width=width, stroke=stroke,
                                     dash=dash)))

    def arrow(x1, y1, x2, y2, *, width=0.5, head=3.0):
        d = np.array([x2 - x1, y2 - y1], float)
        d /= np.linalg.norm(d)
        n = np.array([-d[1], d[0]])
        tip = np.array([x2, y2])
        base = tip - d * head
        line(x1, y1, *base, width=width)
        S.append(_Shape("poly", dict(points=[tuple(tip), tuple(base + n * head * 0.38),
                                             tuple(base - n * head * 0.38)], fill="#000000")))

    dark = board.polarity == "dark_on_light"
    ink, paper_c = ("#000000", "#ffffff") if dark else ("#ffffff", "#000000")
    # outline (cut line) and, for light-on-dark, the dark field
    S.append(_Shape("rect", dict(x=outline_x, y=outline_y, w=outline_w, h=outline_h,
                                 fill=None if dark else "#000000", stroke="#999999",
                                 width=0.2)))
    for k, (px, py) in enumerate(sheet.circles_mm):
        S.append(_Shape("circle", dict(cx=px, cy=py, r=r, fill=ink, index=k)))
    del paper_c

    # corner letters next to their rows, outside the outline
    for name in "ABCD":
        row, col = board.corner_row_col(name)
        px, py = sheet.circles_mm[board.index(row, col)]
        left = col == 0
        x = outline_x - 3.0 if left else outline_x + outline_w + 3.0
        text(x, py + 2.1, name, 6.0, anchor="end" if left else "start", bold=True)

    # origin arrows outside the bottom-left of the outline: x right, y up
    o_x, o_y = outline_x - 12.0, outline_y + outline_h + 7.0
    L = min(30.0, outline_w * 0.6, outline_h * 0.6)
    arrow(o_x, o_y, o_x + L, o_y)
    arrow(o_x, o_y, o_x, o_y - L)
    text(o_x + L + 1.5, o_y + 1.3, "x", 4.0, bold=True)
    text(o_x - 1.2, o_y - L - 1.5, "y", 4.0, bold=True, anchor="middle")
    text(o_x + 3.0, o_y + 5.0,
         "origin A (circle centre): x along a row A–B, y along the rows A–C, z out of the sheet",
         2.4, )

    # header: title, parameters, instructions
    y = MARGIN_MM + 5.0
    text(MARGIN_MM, y, "gantrycal calibration board", 5.0, bold=True)
    text(W - MARGIN_MM, y, f"gantrycal {__version__}", 2.8, anchor="end", fill="#555555")
    pol = "dark circles on light" if dark else "light circles on dark"
    text(MARGIN_MM, y + 6.0,
         f"asymmetric circle grid {board.cols} × {board.rows} (points per row × rows) · "
         f"spacing {_fmt_mm(board.spacing_mm)} mm (row pitch; "
         f"{_fmt_mm(2 * board.spacing_mm)} mm between neighbours in a row)", 3.0)
    text(MARGIN_MM, y + 11.0,
         f"circle Ø {_fmt_mm(board.diameter_mm)} mm · {pol} · circles span {_fmt_mm(bw)} × "
         f"{_fmt_mm(bh)} mm · outline {_fmt_mm(outline_w)} × {_fmt_mm(outline_h)} mm · "
         f"paper {paper} {orient}", 3.0)
    text(MARGIN_MM, y + 16.0,
         "Print at 100 % (actual size, no 'fit to page'), check both rulers, glue flat on a "
         "rigid plate. Enter these values in gantrycal.", 3.0, fill="#333333")

    # rulers: 100 mm horizontal at the bottom, vertical on the left when there is room
    rx, ry = MARGIN_MM + 2.0, H - MARGIN_MM - 10.0
    _ruler(S, line, text, rx, ry, horizontal=True)
    text(rx + 104.0, ry - 1.0, "100 mm — measure: the print scale must be exact", 2.8)
    if outline_x - 14.0 - 22.0 >= MARGIN_MM and area_h >= 104.0:
        vy = area_top + (area_h - 100.0) / 2.0 + 100.0
        _ruler(S, line, text, MARGIN_MM + 8.0, vy, horizontal=False)

    if not fits:
        msg = (f"WARNING: the board ({_fmt_mm(round(need_w, 1))} × {_fmt_mm(round(need_h, 1))} mm "
               f"with labels) does not fit on {paper}: it is cut off. Use "
               + ("A3, " if paper == "A4" else "")
               + "a smaller spacing or fewer circles.")
        sheet.warnings.append(msg)
        text(MARGIN_MM, y + 21.0, msg, 3.0, bold=True, fill="#c00000")
    return sheet


def _ruler(S, line, text, x0: float, y0: float, *, horizontal: bool) -> None:
    """A 100 mm ruler with 1/5/10 mm ticks starting at (x0, y0) (going right or up)."""
    if horizontal:
        line(x0, y0, x0 + 100.0, y0, width=0.3)
    else:
        line(x0, y0, x0, y0 - 100.0, width=0.3)
    for i in range(101):
        t = 4.0 if i % 10 == 0 else 2.5 if i % 5 == 0 else 1.5
        if horizontal:
            line(x0 + i, y0, x0 + i, y0 - t, width=0.15)
            if i % 10 == 0:
                text(x0 + i, y0 + 3.2, str(i), 2.4, anchor="middle")
        else:
            line(x0, y0 - i, x0 + t, y0 - i, width=0.15)
            if i % 10 == 0:
                text(x0 - 1.0, y0 - i + 0.85, str(i), 2.4, anchor="end")


# --------------------------------------------------------------------------------------------
# SVG


def _n(v: float) -> str:
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _render_svg(sheet: BoardSheet) -> str:
    W, H = sheet.width_mm, sheet.height_mm
    b = sheet.board
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_n(W)}mm" height="{_n(H)}mm" '
        f'viewBox="0 0 {_n(W)} {_n(H)}" data-paper="{sheet.paper}" '
        f'data-orientation="{sheet.orientation}">',
        f"<title>gantrycal board {b.cols}x{b.rows}, spacing {b.spacing_mm:g} mm, diameter "
        f"{b.diameter_mm:g} mm, {b.polarity}, 1:1 on {sheet.paper}</title>",
        f'<rect x="0" y="0" width="{_n(W)}" height="{_n(H)}" fill="#ffffff"/>',
    ]
    for s in sheet.shapes:
        a = s.args
        if s.kind == "rect":
            fill = a["fill"] or "none"
            out.append(f'<rect x="{_n(a["x"])}" y="{_n(a["y"])}" width="{_n(a["w"])}" '
                       f'height="{_n(a["h"])}" fill="{fill}" stroke="{a["stroke"]}" '
                       f'stroke-width="{_n(a["width"])}"/>')
        elif s.kind == "circle":
            out.append(f'<circle cx="{_n(a["cx"])}" cy="{_n(a["cy"])}" r="{_n(a["r"])}" '
                       f'fill="{a["fill"]}" data-index="{a["index"]}"/>')
        elif s.kind == "line":
            dash = f' stroke-dasharray="{a["dash"]}"' if a["dash"] else ""
            out.append(f'<line x1="{_n(a["x1"])}" y1="{_n(a["y1"])}" x2="{_n(a["x2"])}" '
                       f'y2="{_n(a["y2"])}" stroke="{a["stroke"]}" '
                       f'stroke-width="{_n(a["width"])}"{dash}/>')
        elif s.kind == "poly":
            pts = " ".join(f"{_n(x)},{_n(y)}" for x, y in a["points"])
            out.append(f'<polygon points="{pts}" fill="{a["fill"]}"/>')
        elif s.kind == "text":
            weight = ' font-weight="bold"' if a["bold"] else ""
            out.append(f'<text x="{_n(a["x"])}" y="{_n(a["y"])}" font-size="{_n(a["size"])}" '
                       f'font-family="Helvetica, Arial, sans-serif" text-anchor="{a["anchor"]}" '
                       f'fill="{a["fill"]}"{weight}>{escape(a["text"])}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------
# PDF (hand-written, one page)


def _rgb(hex_colour: str) -> str:
    h = hex_colour.lstrip("#")
    return " ".join(_n(int(h[i:i + 2], 16) / 255.0) for i in (0, 2, 4))


def _pdf_string(text: str) -> bytes:
    raw = text.encode("cp1252", errors="replace")
    return b"(" + raw.replace(b"\\", b"\\\\").replace(b"(", b"\\(").replace(b")", b"\\)") + b")"


def _render_pdf(sheet: BoardSheet) -> bytes:
    W, H = sheet.width_mm, sheet.height_mm
    ops: list[bytes] = []

    def op(s: str) -> None:
        ops.append(s.encode("ascii"))

    # user space = paper mm, origin top left, y down (one scale, one flip)
    # full precision here: 4 decimals of 72/25.4 would scale the sheet by 16 ppm
    op(f"{PT_PER_MM!r} 0 0 {-PT_PER_MM!r} 0 {H * PT_PER_MM!r} cm")
    for s in sheet.shapes:
        a = s.args
        if s.kind == "rect":
            if a["fill"]:
                op(f"{_rgb(a['fill'])} rg")
            op(f"{_rgb(a['stroke'])} RG {_n(a['width'])} w")
            op(f"{_n(a['x'])} {_n(a['y'])} {_n(a['w'])} {_n(a['h'])} re "
               + ("B" if a["fill"] else "S"))
        elif s.kind == "circle":
            x, y, r = a["cx"], a["cy"], a["r"]
            k = _KAPPA * r
            op(f"{_rgb(a['fill'])} rg")
            op(f"{_n(x + r)} {_n(y)} m "
               f"{_n(x + r)} {_n(y + k)} {_n(x + k)} {_n(y + r)} {_n(x)} {_n(y + r)} c "
               f"{_n(x - k)} {_n(y + r)} {_n(x - r)} {_n(y + k)} {_n(x - r)} {_n(y)} c "
               f"{_n(x - r)} {_n(y - k)} {_n(x - k)} {_n(y - r)} {_n(x)} {_n(y - r)} c "
               f"{_n(x + k)} {_n(y - r)} {_n(x + r)} {_n(y - k)} {_n(x + r)} {_n(y)} c f")
        elif s.kind == "line":
            dash = f"[{a['dash']}] 0 d" if a["dash"] else "[] 0 d"
            op(f"{_rgb(a['stroke'])} RG {_n(a['width'])} w {dash} "
               f"{_n(a['x1'])} {_n(a['y1'])} m {_n(a['x2'])} {_n(a['y2'])} l S")
        elif s.kind == "poly":
            (x0, y0), *rest = a["points"]
            path = f"{_n(x0)} {_n(y0)} m " + " ".join(f"{_n(x)} {_n(y)} l" for x, y in rest)
            op(f"{_rgb(a['fill'])} rg {path} h f")
        elif s.kind == "text":
            size = a["size"]
            w = text_width_mm(a["text"], size, bold=a["bold"])
            x = a["x"] - {"start": 0.0, "middle": w / 2.0, "end": w}[a["anchor"]]
            font = "F2" if a["bold"] else "F1"
            # text matrix flips y back so glyphs are upright in the y-down user space
            ops.append(f"BT {_rgb(a['fill'])} rg /{font} {_n(size)} Tf "
                       f"1 0 0 -1 {_n(x)} {_n(a['y'])} Tm ".encode("ascii")
                       + _pdf_string(a["text"]) + b" Tj ET")
    content = b"\n".join(ops) + b"\n"
    wpt, hpt = _n(W * PT_PER_MM), _n(H * PT_PER_MM)
    b = sheet.board
    title = (f"gantrycal board {b.cols}x{b.rows} spacing {b.spacing_mm:g} mm diameter "
             f"{b.diameter_mm:g} mm {sheet.paper}")
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {wpt} {hpt}] "
         f"/Resources << /Font << /F1 5 0 R /F2 6 0 R >> >> /Contents 4 0 R >>").encode(),
        f"<< /Length {len(content)} >>\nstream\n".encode() + content + b"endstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica-Bold "
        b"/Encoding /WinAnsiEncoding >>",
        b"<< /Title " + _pdf_string(title) + b" /Producer "
        + _pdf_string(f"gantrycal {__version__}") + b" >>",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode()
    out += (f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R /Info {len(objects)} 0 R >>\n"
            f"startxref\n{xref}\n%%EOF\n").encode()
    return bytes(out)


def board_svg(board: Board, *, paper: Paper = "A4", orientation: Orientation = "auto") -> str:
    """The printable sheet as SVG text (see :func:`board_sheet`)."""
    return board_sheet(board, paper=paper, orientation=orientation).to_svg()


def board_pdf(board: Board, *, paper: Paper = "A4", orientation: Orientation = "auto") -> bytes:
    """The printable sheet as PDF bytes (see :func:`board_sheet`)."""
    return board_sheet(board, paper=paper, orientation=orientation).to_pdf()

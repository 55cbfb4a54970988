"""Printable board: exact 1:1 scale in SVG and PDF, A–D labels, ruler, paper fit and warnings."""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from calib_core.board import Board
from calib_core.board_print import PT_PER_MM, board_pdf, board_sheet, board_svg, text_width_mm
from calib_core.errors import InvalidInputError

SVG_NS = "{http://www.w3.org/2000/svg}"
BOARDS = [
    Board(),
    Board(cols=7, rows=13, spacing_mm=15.0, diameter_mm=11.0, polarity="light_on_dark"),
    Board(cols=5, rows=8, spacing_mm=10.0, diameter_mm=7.0),
]


def _svg(sheet_or_text):
    text = sheet_or_text if isinstance(sheet_or_text, str) else sheet_or_text.to_svg()
    return ET.fromstring(text.split("?>", 1)[1])


def _circles(root):
    out = {}
    for c in root.iter(f"{SVG_NS}circle"):
        out[int(c.get("data-index"))] = (float(c.get("cx")), float(c.get("cy")), float(c.get("r")))
    return out


@pytest.mark.parametrize("board", BOARDS, ids=lambda b: f"{b.cols}x{b.rows}")
def test_svg_exact_scale(board):
    paper = "A4" if board.cols < 7 else "A3"
    sheet = board_sheet(board, paper=paper)
    root = _svg(sheet)
    W, H = (210, 297) if paper == "A4" else (297, 420)
    if sheet.orientation == "landscape":
        W, H = H, W
    assert root.get("width") == f"{W}mm" and root.get("height") == f"{H}mm"
    assert root.get("viewBox") == f"0 0 {W} {H}"  # one user unit = 1 mm
    circ = _circles(root)
    assert sorted(circ) == list(range(board.count))
    pts = board.points_mm()
    a = np.array(circ[0][:2])
    for k, (cx, cy, r) in circ.items():
        # board x → paper right, board y → paper up (seen from the printed face, z out)
        assert cx - a[0] == pytest.approx(pts[k, 0] - pts[0, 0], abs=1e-4)
        assert a[1] - cy == pytest.approx(pts[k, 1] - pts[0, 1], abs=1e-4)
        assert r == pytest.approx(board.diameter_mm / 2, abs=1e-9)
    # every circle on the paper
    xy = np.array([c[:2] for c in circ.values()])
    assert xy.min() > 0 and xy[:, 0].max() < W and xy[:, 1].max() < H
    assert sheet.fits and not sheet.warnings


def test_handedness_matches_detector_rule():
    """A→B then A→C turn counter-clockwise on the sheet (calib_core.detect's rule)."""
    b = Board()
    s = board_sheet(b)
    A, B, C = (s.circles_mm[b.corner_index(k)] for k in "ABC")
    ab, ac = B - A, C - A
    # paper y is down: counter-clockwise as seen means a negative cross product here
    assert ab[0] * ac[1] - ab[1] * ac[0] < 0


def test_corner_labels_next_to_their_circles():
    b = Board()
    root = _svg(board_sheet(b))
    circ = _circles(root)
    corners = {k: np.array(circ[b.corner_index(k)][:2]) for k in "ABCD"}
    labels = {t.text: np.array([float(t.get("x")), float(t.get("y"))])
              for t in root.iter(f"{SVG_NS}text") if t.text in ("A", "B", "C", "D")}
    assert set(labels) == set("ABCD")
    for name, pos in labels.items():
        nearest = min(corners, key=lambda k: np.linalg.norm(corners[k] - pos))
        assert nearest == name
    # A bottom left, D top right (paper y down)
    assert corners["A"][1] > corners["C"][1] and corners["B"][0] > corners["A"][0]


def test_ruler_is_100_mm_and_parameters_printed():
    text = board_svg(Board())
    root = _svg(text)
    lines = [(float(e.get("x1")), float(e.get("y1")), float(e.get("x2")), float(e.get("y2")))
             for e in root.iter(f"{SVG_NS}line")]
    long_h = [ln for ln in lines if ln[1] == ln[3] and abs(ln[2] - ln[0] - 100.0) < 1e-9]
    long_v = [ln for ln in lines if ln[0] == ln[2] and abs(ln[1] - ln[3] - 100.0) < 1e-9]
    assert long_h and long_v  # horizontal and vertical 100 mm rulers
    ticks = [ln for ln in lines if ln[0] == ln[2] and abs(ln[1] - long_h[0][1]) < 1e-9]
    xs = sorted(ln[0] - long_h[0][0] for ln in ticks)
    np.testing.assert_allclose(xs, np.arange(101), atol=1e-4)
    for needle in ("4 × 11", "spacing 12 mm", "Ø 9 mm", "dark circles on light", "100 mm",
                   "origin A", "Print at 100 %"):
        assert needle in text, needle


def test_orientation_auto_and_fit_warning():
    wide = Board(cols=8, rows=5, spacing_mm=12.0, diameter_mm=9.0)
    assert board_sheet(wide, paper="A4").orientation == "landscape"
    assert board_sheet(Board(), paper="A4").orientation == "portrait"
    big = BOARDS[1]
    s = board_sheet(big, paper="A4")
    assert not s.fits and s.warnings and "does not fit on A4" in s.warnings[0]
    assert "WARNING" in s.to_svg() and "Use A3" in s.warnings[0]
    assert board_sheet(big, paper="A3").fits
    huge = Board(cols=10, rows=20, spacing_mm=30.0, diameter_mm=20.0)
    s = board_sheet(huge, paper="A3")
    assert not s.fits and "Use A3" not in s.warnings[0]
    forced = board_sheet(Board(), paper="A4", orientation="landscape")
    assert forced.orientation == "landscape" and not forced.fits  # 153 mm tall outline


def test_light_on_dark_colours():
    root = _svg(board_sheet(BOARDS[1], paper="A3"))
    assert {c.get("fill") for c in root.iter(f"{SVG_NS}circle")} == {"#ffffff"}
    assert any(r.get("fill") == "#000000" for r in root.iter(f"{SVG_NS}rect"))


@pytest.mark.parametrize("kw,match", [({"paper": "Letter"}, "unknown paper"),
                                      ({"orientation": "up"}, "unknown orientation")])
def test_bad_options(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        board_sheet(Board(), **kw)


# ---------------------------------------------------------------------------------------------
# PDF


_NUM = r"(-?\d+(?:\.\d+)?)"
_CIRCLE = re.compile(rf"{_NUM} {_NUM} m {_NUM} {_NUM} {_NUM} {_NUM} {_NUM} {_NUM} c "
                     rf"{_NUM} {_NUM} {_NUM} {_NUM} {_NUM} {_NUM} c")


def _pdf_stream(pdf: bytes) -> str:
    m = re.search(rb"stream\n(.*?)endstream", pdf, re.S)
    return m.group(1).decode("latin-1")


@pytest.mark.parametrize("paper", ["A4", "A3"])
def test_pdf_exact_scale(paper):
    board = BOARDS[0] if paper == "A4" else BOARDS[1]
    sheet = board_sheet(board, paper=paper)
    pdf = sheet.to_pdf()
    assert pdf.startswith(b"%PDF-1.4") and pdf.rstrip().endswith(b"%%EOF")
    W, H = sheet.width_mm, sheet.height_mm
    mb = re.search(rb"/MediaBox \[0 0 ([\d.]+) ([\d.]+)\]", pdf)
    assert float(mb.group(1)) == pytest.approx(W * 72 / 25.4, abs=1e-4)
    assert float(mb.group(2)) == pytest.approx(H * 72 / 25.4, abs=1e-4)
    stream = _pdf_stream(pdf)
    cm = re.match(rf"{_NUM} 0 0 {_NUM} 0 {_NUM} cm", stream)
    assert float(cm.group(1)) == pytest.approx(PT_PER_MM, rel=1e-12)
    assert float(cm.group(2)) == pytest.approx(-PT_PER_MM, rel=1e-12)
    assert float(cm.group(3)) == pytest.approx(H * PT_PER_MM, rel=1e-12)
    centres = []
    for m in _CIRCLE.finditer(stream):
        v = [float(x) for x in m.groups()]
        x_r, y = v[0], v[1]  # start at (x + r, y)
        x, y_r = v[6], v[7]  # first arc ends at (x, y + r)
        centres.append((x, y, x_r - x, y_r - y))
    c = np.array(centres)
    assert len(c) == board.count
    np.testing.assert_allclose(c[:, :2], sheet.circles_mm, atol=1e-4)
    np.testing.assert_allclose(c[:, 2:], board.diameter_mm / 2, atol=1e-4)
    # the xref offsets point at the objects
    xref = int(re.search(rb"startxref\n(\d+)", pdf).group(1))
    assert pdf[xref:xref + 4] == b"xref"
    for i, off in enumerate(re.findall(rb"(\d{10}) 00000 n", pdf), start=1):
        assert pdf[int(off):].startswith(f"{i} 0 obj".encode())


def test_text_width_table():
    assert text_width_mm("0123456789", 10.0) == pytest.approx(55.6)
    assert text_width_mm("A", 6.0, bold=True) == pytest.approx(6.0 * 0.722)


@pytest.mark.skipif(shutil.which("pdftoppm") is None or shutil.which("pdftotext") is None,
                    reason="poppler-utils absent (scripts/ensure-pdf-tools.sh)")
def test_pdf_renders_at_scale_and_has_text(tmp_path, artifacts):
    import cv2

    board = Board()
    sheet = board_sheet(board)
    pdf_path = artifacts / "board-A4.pdf"
    pdf_path.write_bytes(sheet.to_pdf())
    (artifacts / "board-A4.svg").write_text(sheet.to_svg())
    text = subprocess.run(["pdftotext", str(pdf_path), "-"], capture_output=True, check=True,
                          timeout=30).stdout.decode()
    for needle in ("gantrycal calibration board", "4 × 11", "Ø 9 mm", "100 mm", "A", "D"):
        assert needle in text, needle
    dpi = 150
    subprocess.run(["pdftoppm", "-r", str(dpi), "-gray", "-png", "-singlefile", str(pdf_path),
                    str(artifacts / "board-A4")], check=True, timeout=60)
    img = cv2.imread(str(artifacts / "board-A4.png"), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    assert abs(h - 297 / 25.4 * dpi) <= 1 and abs(w - 210 / 25.4 * dpi) <= 1
    # rendered circle centres (blob centroids) against the board model, in mm
    n, lab, stats, cent = cv2.connectedComponentsWithStats((img < 128).astype(np.uint8))
    area_px = np.pi * (board.diameter_mm / 2 / 25.4 * dpi) ** 2
    d_px = board.diameter_mm / 25.4 * dpi
    round_ = ((np.abs(stats[:, cv2.CC_STAT_AREA] - area_px) < 0.1 * area_px)
              & (np.abs(stats[:, cv2.CC_STAT_WIDTH] - d_px) < 2)
              & (np.abs(stats[:, cv2.CC_STAT_HEIGHT] - d_px) < 2))
    blobs = (cent[round_] + 0.5) * 25.4 / dpi  # pixel i covers [i, i + 1) px of the page
    assert len(blobs) == board.count
    expected = sheet.circles_mm
    d = np.linalg.norm(blobs[:, None] - expected[None], axis=2).min(axis=1)
    assert d.max() < 0.05  # centroids of 0.17 mm pixels within 0.05 mm of the model
    # the project's detector finds the printed grid and labels circle A where the sheet says
    detect = pytest.importorskip("calib_core.detect")
    det = detect.detect_grid(img, board)
    assert det.found, det.reason
    np.testing.assert_allclose((det.centres_px + 0.5) * 25.4 / dpi, expected, atol=0.05)


def test_board_cli(tmp_path, capsys):
    from cli.main import main

    out = tmp_path / "b.svg"
    assert main(["board", "--format", "svg", "--paper", "A4", "--out", str(out)]) == 0
    assert len(_circles(_svg(out.read_text()))) == 44
    out = tmp_path / "b.pdf"
    assert main(["board", "--paper", "A3", "--cols", "7", "--rows", "13", "--spacing", "15",
                       "--diameter", "11", "--polarity", "light_on_dark", "--out",
                       str(out)]) == 0
    assert out.read_bytes() == board_pdf(BOARDS[1], paper="A3")
    capsys.readouterr()
    assert main(["board", "--paper", "A4", "--cols", "7", "--rows", "13", "--spacing", "15",
                       "--diameter", "11", "--out", str(tmp_path / "c.pdf")]) == 0
    assert "warning: WARNING: the board" in capsys.readouterr().err
    assert main(["board", "--out", str(tmp_path / "b.png")]) == 2
    assert "cannot tell the format" in capsys.readouterr().err
    assert main(["board", "--diameter", "20", "--out", str(tmp_path / "d.svg")]) == 2
    assert "overlap" in capsys.readouterr().err
    assert main(["board", "--format", "svg", "--out", "-"]) == 0
    assert capsys.readouterr().out.startswith("<?xml")

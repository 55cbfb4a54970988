"""Report: self-contained HTML (no external URL), content, PDF page count and text, page images."""

from __future__ import annotations

import html
import re
import shutil
import subprocess
from datetime import UTC, datetime

import numpy as np
import pytest

from calib_core import __version__
from calib_core.errors import InvalidInputError
from calib_core.report import (
    PdfRendererMissingError,
    build_report_html,
    find_chromium,
    html_to_pdf,
    station_thumbnail,
    write_report,
)
from calib_core.verify import VerificationResult

CREATED = datetime(2026, 12, 13, 9, 30, tzinfo=UTC)
needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="no chromium (run scripts/ensure-chromium.sh)")


@pytest.fixture(scope="module")
def solved():
    from calib_core.pipeline import calibrate
    from calib_core.simulate import simulate_session

    session, _ = simulate_session(5)
    session.meta.update({"robot_id": "gantry-7", "camera_id": "cam-3", "operator": "J. Doe"})
    return session, calibrate(session)


@pytest.fixture(scope="module")
def report_html(solved):
    session, outcome = solved
    return build_report_html(outcome, session, created=CREATED, source="sim-5.zip")


def _without_data_uris(text: str) -> str:
    return re.sub(r"data:[\w/+.-]+;base64,[A-Za-z0-9+/=]+", "data:", text)


def assert_self_contained(text: str) -> None:
    t = _without_data_uris(text)
    assert not re.search(r"https?://", t), re.search(r".{40}https?://.{40}", t)
    assert "//" not in t, re.search(r".{40}//.{40}", t)  # no protocol-relative URL either
    for m in re.finditer(r"""\b(src|href|xlink:href)\s*=\s*["']?([^"'\s>]*)""", t):
        value = m.group(2)
        assert value.startswith("data:") or (m.group(1) != "src" and value.startswith("#")), \
            m.group(0)
    for m in re.finditer(r"url\(\s*['\"]?([^)'\"]*)", t):
        assert m.group(1).startswith(("#", "data:")), m.group(0)
    assert "@import" not in t and "<link" not in t and "<script" not in t


def test_html_has_no_external_reference(report_html):
    assert_self_contained(report_html)


def test_html_content(solved, report_html):
    session, outcome = solved
    h = report_html
    r = outcome.result
    for needle in ("2026-12-13 09:30 UTC", f"gantrycal {__version__}", "gantry-7", "cam-3",
                   "J. Doe", "sim-5.zip", "4 × 11", "12 mm row pitch", "9 mm",
                   "dark on light", "lsq", "plane", "1σ", "R = Rz(A)·Ry(B)·Rx(C)",
                   "Quaternion, scalar first", "Touches", "Diagnostics", "Verification"):
        assert needle in h, needle
    # matrix, quaternion and Euler numbers as printed
    M = r.cam2tool
    assert f"{M[0, 0]:.6f}" in h and f"{M[2, 3]:.4f}" in h
    q = r.quaternion_wxyz()
    assert f"w {q[0]:+.6f}, x {q[1]:+.6f}" in h
    a, b, c = r.euler_zyx_deg()
    assert f"A {a:+.4f}, B {b:+.4f}, C {c:+.4f}" in h
    assert f"± {r.translation_sigma_mm[0]:.4f}" in h
    for t in r.touch_residuals:
        assert f"{t.norm_mm:.4f}" in h
    for d in r.diagnostics:
        assert d.message.replace("'", "&#x27;") in h
    v = outcome.verification
    assert v.passed and "badge'>PASS<" in h
    assert f"mean {v.mean_mm:.3f} mm · RMS {v.rms_mm:.3f} mm · max {v.max_mm:.3f} mm" in h
    # one thumbnail per station, two inline plots, the tolerance line in the bar chart
    n_st = len(session.stations) + len(session.verification_stations)
    assert h.count("src='data:image/jpeg;base64,") == n_st
    assert len(re.findall(r"<svg\b", h)) == 2
    assert f"tolerance {v.tolerance_mm:.3f} mm" in h
    # svg ids are unique across the inlined figures
    ids = re.findall(r'\bid="([^"]+)"', h)
    assert len(ids) == len(set(ids))


def test_report_shows_the_noise_the_solve_used(solved):
    """The σ the solve used (estimated or the setting) and the prior-vs-data sentence."""
    from dataclasses import replace

    from calib_core.solve import Diagnostic

    session, outcome = solved
    r = outcome.result
    h = build_report_html(outcome, session, created=CREATED)
    n = r.noise
    assert set(n["source"].values()) == {"estimated"}
    assert (f"camera {n['camera_mm']:.4f}, robot {n['robot_mm']:.4f}, touch "
            f"{n['touch_mm']:.4f} mm (estimated)") in h
    sentence = ("The touches scatter 0.090 mm (1σ per axis), the setting says 0.020 mm: the "
                "solve uses the measured value; correct the setting (--touch-sigma) if it is "
                "wrong.")
    assert sentence not in h
    noisy = replace(r, noise={**n, "touch_mm": 0.09, "source": {**n["source"],
                                                                "robot": "prior"}},
                    diagnostics=[*r.diagnostics, Diagnostic(
                        "noise_touch_mismatch", "warning", sentence, 0.09)])
    h2 = build_report_html(replace(outcome, result=noisy), session, created=CREATED)
    row = h2[h2.index("noise used (1σ)"):]
    row = row[:row.index("</tr>")]
    assert "touch 0.0900 mm (estimated)" in row and sentence.replace("'", "&#x27;") in row


def test_fail_and_not_verified(solved):
    session, outcome = solved
    import dataclasses

    strict = VerificationResult(outcome.verification.points, tolerance_mm=0.001)
    h = build_report_html(dataclasses.replace(outcome, verification=strict), session)
    assert "badge'>FAIL<" in h and "badge'>PASS<" not in h
    assert "&gt; tolerance 0.001 mm" in h
    h = build_report_html(dataclasses.replace(outcome, verification=None,
                                              verification_stations=[]), session)
    assert "NOT VERIFIED" in h and "badge'>PASS<" not in h and "badge'>FAIL<" not in h
    assert h.count("<svg") == 0
    assert_self_contained(h)


def test_thumbnail_draws_centres_on_16_bit_image():
    import cv2

    from calib_core.board import Board

    img = np.full((120, 160), 20000, np.uint16)
    centres = np.array([[20.0 + 10 * (i % 4), 20.0 + 8 * (i // 4)] for i in range(44)])
    jpg = station_thumbnail(img, centres, Board())
    im = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    assert im.shape == (120, 160, 3)
    g = im[:, :, 1].astype(int) - im[:, :, 0].astype(int)
    assert (g > 100).sum() > 50  # green markers drawn
    assert station_thumbnail(img, None).startswith(b"\xff\xd8")


def test_write_report_rejects_other_suffix(solved, tmp_path):
    session, outcome = solved
    with pytest.raises(InvalidInputError, match="must end in .html or .pdf"):
        write_report(outcome, session, tmp_path / "report.docx")


def test_missing_chromium_is_a_typed_error(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("GANTRYCAL_CHROMIUM", raising=False)
    with pytest.raises(PdfRendererMissingError, match="no Chromium"):
        html_to_pdf("<html></html>")


def _pdf_pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type\s*/Page(?!s)", pdf))


def _pdf_text(path) -> str | None:
    if shutil.which("pdftotext") is None:
        return None
    return subprocess.run(["pdftotext", "-layout", str(path), "-"], capture_output=True,
                          check=True, timeout=30).stdout.decode("utf-8", "replace")


@needs_chromium
def test_pdf_pages_text_and_images(solved, report_html, tmp_path, artifacts):
    session, outcome = solved
    pdf = html_to_pdf(report_html)
    assert pdf.startswith(b"%PDF-")
    # summary · touches/diagnostics · stations · verification
    assert _pdf_pages(pdf) == 4
    out = artifacts / "report.pdf"
    out.write_bytes(pdf)
    (artifacts / "report.html").write_text(report_html, encoding="utf-8")
    text = _pdf_text(out)
    if text is None:
        pytest.skip("pdftotext absent (scripts/ensure-pdf-tools.sh): page count checked only")
    flat = re.sub(r"\s+", " ", text)
    for needle in ("Hand-eye calibration report", "gantry-7", "cam-3", "J. Doe", "PASS",
                   "cam2tool", "Touches", "Diagnostics", "Stations", "Verification",
                   f"gantrycal {__version__}"):
        assert needle in flat, needle
    v = outcome.verification
    assert f"max |e| {v.max_mm:.3f} mm" in flat
    if shutil.which("pdftoppm"):
        for old in artifacts.glob("report-page-*.png"):
            old.unlink()
        subprocess.run(["pdftoppm", "-r", "70", "-png", str(out),
                        str(artifacts / "report-page")], check=True, timeout=60)
        assert len(list(artifacts.glob("report-page-*.png"))) == 4


@needs_chromium
def test_report_cli_pdf_and_bad_suffix(solved, tmp_path, capsys, monkeypatch):
    import cli.export
    from calib_core.formats import write_bundle
    from cli.main import main

    session, outcome = solved
    bundle = write_bundle(session, tmp_path / "bundle")
    assert main(["report", str(bundle), "--out", str(tmp_path / "r.txt")]) == 2
    assert "must end in .html or .pdf" in capsys.readouterr().err
    out = tmp_path / "r.pdf"
    assert main(["report", str(bundle), "--out", str(out), "--method", "lsq"]) == 0
    assert _pdf_pages(out.read_bytes()) == 4
    # the html path with the solve reused (the bundle → solve path ran just above)
    monkeypatch.setattr(cli.export, "_solve", lambda args, **kw: solved)
    out_html = tmp_path / "r.html"
    assert main(["report", str(bundle), "--out", str(out_html)]) == 0
    assert_self_contained(out_html.read_text("utf-8"))


@pytest.fixture(scope="module")
def report_html_zh(solved):
    session, outcome = solved
    return build_report_html(outcome, session, created=CREATED, source="sim-5.zip",
                             lang="zh-CN")


def test_report_in_chinese(solved, report_html_zh):
    """Titles, labels, verdict and findings from the catalog in 简体中文; numbers unchanged."""
    from calib_core import catalog

    session, outcome = solved
    html_zh = report_html_zh
    assert "<html lang='zh-CN'>" in html_zh
    assert_self_contained(html_zh)
    body = re.sub(r"<svg.*?</svg>", "", html_zh, flags=re.S)
    for code in ("report_touches_title", "report_diagnostics_title", "report_stations_title",
                 "report_verification_title", "report_result_title", "report_board_title"):
        assert f">{catalog.render(code, lang='zh-CN')}<" in body, code
    assert catalog.render("report_title", {"robot": "gantry-7"}, "zh-CN") in body
    # no English section title or label left in the page (outside the plots)
    for english in (">Touches<", ">Diagnostics<", ">Stations<", ">Verification<",
                    "Hand-eye calibration report", ">operator<", "per axis"):
        assert english not in body, english
    # each diagnostic is its catalog sentence in Chinese
    for d in outcome.result.diagnostics:
        code = d.extra.get("message_code") or d.code
        if catalog.has(code):
            text = catalog.render(code, d.extra.get("params") or {}, "zh-CN")
            assert html.escape(text) in body, code
    v = outcome.verification
    assert f"{v.max_mm:.3f}" in body
    # the plots' labels too
    assert catalog.render("report_plot_bars_title", lang="zh-CN") in html_zh


@needs_chromium
def test_pdf_in_chinese_renders_cjk_text(report_html_zh, artifacts):
    pdf = html_to_pdf(report_html_zh)
    assert _pdf_pages(pdf) == 4
    out = artifacts / "report-zh-CN.pdf"
    out.write_bytes(pdf)
    text = _pdf_text(out)
    if text is None:
        pytest.skip("pdftotext absent (scripts/ensure-pdf-tools.sh): page count checked only")
    flat = re.sub(r"\s+", " ", text)
    for needle in ("手眼标定报告", "gantry-7", "J. Doe", "通过", "触碰", "诊断", "工位", "验证",
                   "cam2tool"):
        assert needle in flat, needle
    if shutil.which("pdftoppm"):
        subprocess.run(["pdftoppm", "-r", "60", "-png", "-f", "1", "-l", "2", str(out),
                        str(artifacts / "report-zh-CN-page")], check=True, timeout=60)


def test_report_cli_lang(solved, tmp_path, monkeypatch):
    import cli.export
    from cli.main import main

    monkeypatch.setattr(cli.export, "_solve", lambda args, **kw: solved)
    out = tmp_path / "r.html"
    assert main(["report", str(tmp_path), "--out", str(out), "--lang", "zh-CN"]) == 0
    assert "手眼标定报告" in out.read_text("utf-8")


def _report_text(page: str) -> str:
    """The report's visible text outside the plots (tags, CSS and SVG dropped)."""
    body = re.sub(r"<svg.*?</svg>|<style>.*?</style>", "", page, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", " ", body))


def test_report_in_chinese_has_no_english_words_left(solved, report_html, report_html_zh):
    """Noise groups and sources, the conventions' titles and notes, the method and lift names:
    all from the catalog; only technical names (TCP, RMS, KUKA, lsq, …) stay Latin."""
    from dataclasses import replace

    from calib_core import catalog

    session, outcome = solved
    r = outcome.result
    n = r.noise
    en, zh = _report_text(report_html), _report_text(report_html_zh)
    for word in ("estimated", "Euler", "Quaternion", "KUKA-style", "rotation vector",
                 "Least squares", "Plane fit", "camera", "robot", "touch"):
        assert word in en and word not in zh, word
    # one source prior, one estimated (the per-group form); a noise setting left to the data
    mixed = replace(r, noise={**n, "source": {**n["source"], "robot": "prior"}},
                    options={**r.options, "noise": {"robot_mm": 0.01, "touch_mm": None}})
    zh_mixed = _report_text(build_report_html(replace(outcome, result=mixed), session,
                                              created=CREATED, lang="zh-CN"))
    for text in (zh, zh_mixed):
        assert not re.findall(r"[A-Za-z]{3,}[\s,]+[A-Za-z]{3,}", text)
        assert catalog.render("choice_method_lsq", lang="zh-CN") in text
        assert catalog.render("report_noise_source_estimated", lang="zh-CN") in text
        assert "estimated" not in text and "prior" not in text
    assert catalog.render("report_noise_source_prior", lang="zh-CN") in zh_mixed
    assert "机器人 0.01 mm" in zh_mixed


def test_a_noise_setting_finding_names_the_setting_for_every_surface():
    """In the report the noise warning names the session field, the CLI flag and the wizard's
    field, in the report's language — not the CLI flag alone."""
    from calib_core import report
    from calib_core.solve import _noise_findings

    noise = {"prior": {"touch_mm": 0.02, "robot_mm": 0.01}, "touch_mm": 0.09, "robot_mm": 0.01,
             "source": {"touch": "estimated", "robot": "estimated"}}
    (d,) = _noise_findings(noise)
    assert "--touch-sigma" in d.message  # the CLI's sentence
    en = report._diagnostic_text(d)
    assert "touch_sigma_mm" in en and "--touch-sigma" in en and "Touch accuracy" in en
    token = report._LANG.set("zh-CN")
    try:
        zh = report._diagnostic_text(d)
    finally:
        report._LANG.reset(token)
    assert "触碰精度" in zh and "setting" not in zh

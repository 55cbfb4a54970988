"""Calibration report: one self-contained HTML page (and the same page as PDF via Chromium).

Self-contained means no external reference at all: station thumbnails are ``data:image/jpeg``
URIs, plots are matplotlib figures inlined as ``<svg>`` (text kept as text, ids made unique per
figure, XML prologue, RDF metadata and namespace URLs removed), the CSS is inline. The page is
laid out for A4 portrait with explicit page breaks: 1 summary and result, 2 touches, diagnostics
and stations, 3 verification.

Language: ``lang`` (``en``, ``zh-CN``) picks the catalog (calib_core/catalog/) every title, label
and sentence of the page is rendered from (findings from their codes); numbers and technical
names (cam2tool, convention names) stay as they are. The CSS lists a CJK font after the Latin
ones so Chinese text renders in the HTML view and in the PDF.

PDF: the HTML is printed by headless Chromium (``--print-to-pdf``, the browser the browser tests
already use). Chromium renders exactly what the HTML view shows (same CSS, fonts and SVG), so
there is one layout to maintain; a Python HTML-to-PDF library would re-implement CSS and SVG
with its own gaps. Found as ``$GANTRYCAL_CHROMIUM``, ``chromium``, ``chromium-browser``,
``google-chrome``; when absent :class:`PdfRendererMissingError` says how to install it.
"""

from __future__ import annotations

import base64
import contextvars
import html
import io
import math
import os
import re
import shutil
import subprocess
import tempfile
import warnings
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from . import __version__, catalog
from .errors import CalibError, InvalidInputError
from .exports import CONVENTIONS, robot_conventions
from .options import choice_label_code
from .session import Session
from .transforms import nearest_rotation

THUMB_WIDTH_PX = 480
PDF_TIMEOUT_S = 90.0

_STATION_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2",
                    "#7f7f7f", "#bcbd22", "#17becf", "#d62728"]


class PdfRendererMissingError(CalibError):
    """No Chromium to print the HTML report to PDF."""

    code = "pdf_renderer_missing"


class PdfRenderError(CalibError):
    """Chromium ran but produced no PDF."""

    code = "pdf_render_failed"


# --------------------------------------------------------------------------------------------
# small formatting helpers

#: the language of the report being built (set by :func:`build_report_html`)
_LANG: contextvars.ContextVar[str] = contextvars.ContextVar("report_lang", default="en")


def _t(code: str, **params: Any) -> str:
    """A catalog text in the report's language, HTML-escaped."""
    return html.escape(catalog.render(code, params, _LANG.get()))


def _diagnostic_text(d) -> str:
    """A solve diagnostic in the report's language (its catalog code), HTML-escaped. A finding
    that asks to correct a setting names it for every surface (session field, CLI flag,
    wizard field), not the CLI flag alone: the report is read by whoever made the session."""
    params = dict(d.extra.get("params") or {})
    if d.extra.get("setting_field") and "flag" in params:
        params["flag"] = {"code": f"report_setting_{d.extra['setting_field']}", "params": {}}
    return _say({"code": d.extra.get("message_code") or d.code, "params": params,
                 "message": d.message})


def _say(item: dict | str | None) -> str:
    """A sentence ``{code, params, message}`` in the report's language, HTML-escaped."""
    return html.escape(catalog.render_item(item, _LANG.get()))


def _e(x: Any) -> str:
    return html.escape("—" if x is None or x == "" else str(x))


def _num(x, digits: int = 3, *, sign: bool = False) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "—"
    if not math.isfinite(v):
        return "—"
    return f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"


def _vec(v, digits: int = 3) -> str:
    return ", ".join(_num(x, digits, sign=True) for x in np.asarray(v, float).ravel())


# --------------------------------------------------------------------------------------------
# embedded images and plots


def _to_bgr_u8(image: np.ndarray) -> np.ndarray:
    im = np.asarray(image)
    if im.dtype != np.uint8:
        f = im.astype(np.float64)
        lo, hi = np.percentile(f, [0.5, 99.5])
        im = np.clip((f - lo) * (255.0 / max(hi - lo, 1e-9)), 0, 255).astype(np.uint8)
    if im.ndim == 2:
        return cv2.cvtColor(im, cv2.COLOR_GRAY2BGR)
    if im.shape[2] == 4:
        return cv2.cvtColor(im, cv2.COLOR_BGRA2BGR)
    return im.copy()


def station_thumbnail(image: np.ndarray, centres_px: np.ndarray | None, board=None,
                      *, width_px: int = THUMB_WIDTH_PX) -> bytes:
    """JPEG bytes of ``image`` scaled to ``width_px`` with the detected centres drawn.

    ``centres_px`` (N, 2) [u, v] px in point-index order (None when not found); with ``board``
    the corners A–D are labelled.
    """
    bgr = _to_bgr_u8(image)
    h, w = bgr.shape[:2]
    s = min(1.0, width_px / float(w))
    if s < 1.0:
        bgr = cv2.resize(bgr, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
    if centres_px is not None and len(centres_px):
        c = np.asarray(centres_px, float) * s
        nn = np.sort(np.linalg.norm(c[:, None] - c[None], axis=2), axis=1)[:, 1]
        r = int(max(3, min(12, 0.28 * float(np.median(nn)))))
        for u, v in c:
            if np.isfinite(u) and np.isfinite(v):
                cv2.circle(bgr, (round(u * 16), round(v * 16)), r * 16, (0, 200, 0), 1,
                           cv2.LINE_AA, shift=4)
                cv2.drawMarker(bgr, (round(u), round(v)), (0, 200, 0), cv2.MARKER_CROSS,
                               max(3, r // 2), 1, cv2.LINE_AA)
        if board is not None:
            for name in "ABCD":
                k = board.corner_index(name)
                if k < len(c) and np.all(np.isfinite(c[k])):
                    u, v = c[k]
                    cv2.circle(bgr, (round(u * 16), round(v * 16)), (r + 2) * 16, (0, 0, 230),
                               2, cv2.LINE_AA, shift=4)
                    org = (round(u + r + 3), round(v - r - 3))
                    cv2.putText(bgr, name, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255),
                                4, cv2.LINE_AA)
                    cv2.putText(bgr, name, org, cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 230), 2,
                                cv2.LINE_AA)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 88])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 BGR image
        raise InvalidInputError(message_code="err_thumbnail_encode")
    return buf.tobytes()


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


_SVG_ID = re.compile(r'\bid="([^"]+)"')


#: CJK fonts tried after the Latin ones (Debian fonts-wqy-microhei, Noto CJK)
_CJK_FONTS = ["WenQuanYi Micro Hei", "Noto Sans CJK SC", "Noto Sans SC"]


def inline_svg(fig, prefix: str) -> str:
    """A matplotlib figure as an inline ``<svg>`` element without any URL in it.

    Text stays text (``svg.fonttype: none``); ids get ``prefix`` so several figures can share
    a page; the XML prologue, DOCTYPE, RDF metadata and namespace declarations (all URLs) are
    dropped (HTML parsers do not need them), ``xlink:href`` becomes SVG 2 ``href``.
    """
    import matplotlib

    buf = io.StringIO()
    # text stays text: a CJK glyph missing from matplotlib's font only affects its layout
    # estimate; the browser draws it with the page's CJK font
    with warnings.catch_warnings(), matplotlib.rc_context({
            "svg.fonttype": "none", "svg.hashsalt": prefix,
            "font.family": ["DejaVu Sans", *_CJK_FONTS, "sans-serif"]}):
        warnings.filterwarnings("ignore", "Glyph .* missing from font", UserWarning)
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    svg = buf.getvalue()
    svg = svg[svg.index("<svg"):]
    svg = re.sub(r"<metadata>.*?</metadata>\s*", "", svg, flags=re.S)
    svg = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", svg)
    svg = svg.replace("xlink:href=", "href=")
    svg = _SVG_ID.sub(lambda m: f'id="{prefix}-{m.group(1)}"', svg)
    svg = re.sub(r'href="#([^"]+)"', lambda m: f'href="#{prefix}-{m.group(1)}"', svg)
    svg = re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{prefix}-{m.group(1)})", svg)
    # scale with the page: keep the viewBox, let CSS set the size
    svg = re.sub(r'^<svg([^>]*?)\swidth="[^"]*"\s+height="[^"]*"',
                 r'<svg\1 class="plot" preserveAspectRatio="xMidYMid meet"', svg, count=1)
    return svg


def _plot_text(code: str, **params: Any) -> str:
    """A plot label in the report's language (matplotlib text: not HTML)."""
    return catalog.render(code, params, _LANG.get())


def _figure(w_in: float, h_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w_in, h_in), layout="constrained")


def error_bar_chart(verification) -> str:
    """Per-point |e| bars (paper eq. 21) with the tolerance line, as inline SVG."""
    pts = verification.points
    n = np.array([p.norm_mm for p in pts])
    tol = verification.tolerance_mm
    fig = _figure(7.2, 2.5)
    ax = fig.subplots()
    x = np.arange(len(pts))
    colours = ["#2e7d32" if v <= tol else "#c62828" for v in n]
    ax.bar(x, n, color=colours, width=0.7, zorder=2)
    ax.axhline(tol, color="#c62828", ls="--", lw=1.2, zorder=3,
               label=_plot_text("report_plot_tolerance", tol=f"{tol:.3f}"))
    ax.axhline(verification.rms_mm, color="#555555", ls=":", lw=1.0, zorder=3,
               label=_plot_text("report_plot_rms", rms=f"{verification.rms_mm:.3f}"))
    ax.set_xticks(x, [f"{p.station} {p.label}" for p in pts], rotation=60, ha="right",
                  fontsize=7)
    ax.set_ylabel("|e| (mm)")
    ax.set_ylim(0, max(tol * 1.3, float(n.max()) * 1.15))
    ax.set_xlim(-0.6, len(pts) - 0.4)
    ax.grid(axis="y", color="#dddddd", zorder=0)
    ax.legend(loc="upper left", fontsize=7, frameon=False, ncols=2)
    ax.set_title(_plot_text("report_plot_bars_title"), fontsize=9)
    return inline_svg(fig, "bars")


def error_vector_plot(verification) -> str:
    """Error vectors e (base X, Y, Z mm) from the origin, two projections, tolerance circle."""
    pts = verification.points
    E = np.array([p.error_mm for p in pts], float)
    tol = verification.tolerance_mm
    lim = 1.15 * max(tol, float(np.abs(E).max()))
    stations = list(dict.fromkeys(p.station for p in pts))
    fig = _figure(7.2, 2.9)
    axes = fig.subplots(1, 2)
    titles = [_plot_text("report_plot_top"), _plot_text("report_plot_side")]
    for ax, (i, j), title in zip(axes, [(0, 1), (0, 2)], titles, strict=True):
        t = np.linspace(0, 2 * np.pi, 181)
        ax.plot(tol * np.cos(t), tol * np.sin(t), color="#c62828", ls="--", lw=1.0,
                label=_plot_text("report_plot_tolerance", tol=f"{tol:.3f}"))
        ax.axhline(0, color="#bbbbbb", lw=0.6)
        ax.axvline(0, color="#bbbbbb", lw=0.6)
        for s_i, st in enumerate(stations):
            col = _STATION_COLOURS[s_i % len(_STATION_COLOURS)]
            sel = [k for k, p in enumerate(pts) if p.station == st]
            for k in sel:
                ax.annotate("", xy=(E[k, i], E[k, j]), xytext=(0, 0),
                            arrowprops={"arrowstyle": "-|>", "color": col, "lw": 1.0,
                                        "shrinkA": 0, "shrinkB": 0, "mutation_scale": 8})
            ax.plot(E[sel, i], E[sel, j], "o", ms=3, color=col, label=st)
            for k in sel:
                ax.annotate(pts[k].label, (E[k, i], E[k, j]), fontsize=6, color=col,
                            xytext=(3, 2), textcoords="offset points")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel(f"e{'XYZ'[i]} (mm)", fontsize=8)
        ax.set_ylabel(f"e{'XYZ'[j]} (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(title, fontsize=9)
    axes[1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=7, frameon=False)
    return inline_svg(fig, "vectors")


# --------------------------------------------------------------------------------------------
# page


_CSS = """
@page { size: A4 portrait; margin: 12mm 12mm 14mm 12mm; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, "WenQuanYi Micro Hei",
  "Noto Sans CJK SC", sans-serif; font-size: 9.5pt;
  color: #1a1a1a; margin: 0 auto; max-width: 190mm; line-height: 1.35; }
@media screen { body { padding: 10mm 0; } }
h1 { font-size: 17pt; margin: 0 0 1mm 0; }
h2 { font-size: 12pt; margin: 5mm 0 2mm 0; border-bottom: 1.5px solid #333; padding-bottom: 1mm; }
h3 { font-size: 10pt; margin: 3mm 0 1.5mm 0; }
.page { break-before: page; }
.sub { color: #555; margin: 0 0 3mm 0; }
table { border-collapse: collapse; margin: 1mm 0 2mm 0; }
table.pts { font-size: 8pt; width: 100%; }
table.pts td, table.pts th { padding: 0.4mm 1.5mm; }
td.mono { white-space: nowrap; font-size: 8pt; }
td, th { padding: 0.8mm 2.2mm; text-align: left; vertical-align: top; }
th { background: #f0f0f0; font-weight: 600; }
table.grid td, table.grid th { border: 0.5px solid #bbb; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; }
.mono { font-family: "DejaVu Sans Mono", "Liberation Mono", monospace; font-size: 9pt; }
table.matrix td { font-family: "DejaVu Sans Mono", monospace; text-align: right;
  padding: 0.6mm 3mm; font-size: 9pt; }
table.matrix { border-left: 1.5px solid #333; border-right: 1.5px solid #333; }
.kv th { background: none; color: #555; font-weight: normal; padding-left: 0; width: 30mm; }
.verdict { display: flex; align-items: center; gap: 6mm; border: 2px solid; border-radius: 2mm;
  padding: 3mm 5mm; margin: 3mm 0; }
.verdict .badge { font-size: 26pt; font-weight: 700; letter-spacing: 1px; color: #fff;
  padding: 1mm 5mm; border-radius: 1.5mm; white-space: nowrap; }
.pass { border-color: #2e7d32; } .pass .badge { background: #2e7d32; }
.fail { border-color: #c62828; } .fail .badge { background: #c62828; }
.none { border-color: #777; } .none .badge { background: #777; font-size: 18pt; }
.cols { display: flex; gap: 6mm; } .cols > div { flex: 1; min-width: 0; }
.cols.head > div:last-child { flex: 1.5; }
ul.diag { list-style: none; padding: 0; margin: 0; }
ul.diag li { padding: 0.6mm 0 0.6mm 6mm; text-indent: -6mm; }
.sev { display: inline-block; width: 5mm; text-indent: 0; font-weight: 700; }
.sev-info { color: #1565c0; } .sev-warning { color: #e65100; } .sev-error { color: #c62828; }
.thumbs { display: grid; grid-template-columns: repeat(4, 1fr); gap: 2.5mm; }
.thumbs figure { margin: 0; break-inside: avoid; }
.thumbs img { width: 100%; display: block; border: 0.5px solid #999; }
.thumbs figcaption { font-size: 7pt; color: #333; margin-top: 0.5mm; }
svg.plot { width: 100%; height: auto; display: block; }
.small { font-size: 8pt; color: #555; }
.warn { color: #c62828; font-weight: 600; }
footer { margin-top: 4mm; font-size: 7.5pt; color: #777; }
"""


def _kv(rows: list[tuple[str, str]]) -> str:
    return "<table class='kv'>" + "".join(
        f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def _verdict(verification) -> str:
    if verification is None:
        return (f"<div class='verdict none'><span class='badge'>{_t('report_not_verified')}"
                f"</span><div>{_t('report_not_verified_text')}</div></div>")
    ok = verification.passed
    cls, word = ("pass", _t("report_pass")) if ok else ("fail", _t("report_fail"))
    rel = "≤" if ok else ">"
    line = _t("report_verdict_max", max=f"{verification.max_mm:.3f}", rel=rel,
              tol=f"{verification.tolerance_mm:.3f}")
    stats = _t("report_verdict_stats", mean=f"{verification.mean_mm:.3f}",
               rms=f"{verification.rms_mm:.3f}", max=f"{verification.max_mm:.3f}",
               n=str(len(verification.points)))
    return (f"<div class='verdict {cls}'><span class='badge'>{word}</span><div>"
            f"<b>{line}</b><br>{stats}</div></div>")


def _matrix_table(M: np.ndarray) -> str:
    rows = []
    for r in range(4):
        cells = [f"{M[r, c]:.6f}" for c in range(3)] + [f"{M[r, 3]:.4f}"]
        rows.append("<tr>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
    return "<table class='matrix'>" + "".join(rows) + "</table>"


def _result_section(result) -> str:
    M = np.asarray(result.cam2tool, float)
    conv = robot_conventions(M)
    ortho = float(np.abs(M[:3, :3] - nearest_rotation(M[:3, :3])).max())
    sig_t = np.asarray(result.translation_sigma_mm, float)
    sig_r = np.asarray(result.rotation_sigma_deg, float)
    t = M[:3, 3]
    def pm(v) -> str:
        return f"± {v:.4f}" if math.isfinite(float(v)) else "—"

    trans = "".join(
        f"<tr><td>{ax}</td><td class='n'>{t[i]:.4f}</td><td class='n'>{pm(sig_t[i])}</td>"
        f"<td class='n'>{pm(sig_r[i])}</td></tr>" for i, ax in enumerate("XYZ"))
    if not (np.all(np.isfinite(sig_t)) and np.all(np.isfinite(sig_r))):
        trans += ("<tr><td colspan='4' class='small'>"
                  f"{_t('report_not_estimated', method=result.method)}</td></tr>")
    rot_rows = []
    for c in CONVENTIONS:
        if c.key == "quaternion_xyzw":
            continue
        v = conv[c.key]["values"]
        digits = 4 if c.unit == "deg" else 6
        vals = ", ".join(f"{lab} {x:+.{digits}f}" for lab, x in zip(c.labels, v, strict=True))
        unit = "" if c.unit == "1" else f" {c.unit}"
        lang = _LANG.get()
        rot_rows.append(f"<tr><td>{_e(c.text('title', lang))}</td>"
                        f"<td class='mono'>{_e(vals)}{unit}</td><td class='small'>"
                        f"{_e(c.text('formula', lang))}<br>{_e(c.text('used_by', lang))}</td></tr>")
    note = ""
    if ortho > 1e-9:
        text = _t("report_not_orthonormal", dev=f"{ortho:.1e}", method=result.method)
        note = f"<p class='small'>{text}</p>"
    return (
        f"<h2>{_t('report_result_title')}</h2>"
        f"<p class='small'>{_t('report_result_intro')}</p>"
        f"<div class='cols'><div><h3>{_t('report_matrix_title')}</h3>" + _matrix_table(M) +
        f"</div><div><h3>{_t('report_translation_title')}</h3>"
        f"<table class='grid'><tr><th>{_t('report_col_axis')}</th>"
        f"<th class='n'>{_t('report_col_t')}</th><th class='n'>{_t('report_col_sigma_t')}</th>"
        f"<th class='n'>{_t('report_col_sigma_rotation')}</th></tr>" + trans +
        f"</table><p class='small'>{_t('report_sigma_rotation_note')}</p>"
        "</div></div>"
        f"<h3>{_t('report_rotation_title')}</h3><table class='grid'><tr>"
        f"<th>{_t('report_col_convention')}</th><th>{_t('report_col_values')}</th>"
        f"<th>{_t('report_col_meaning')}</th></tr>" + "".join(rot_rows) + "</table>" + note
    )


def _setup_section(session: Session, result, outcome) -> str:
    b = session.board
    w, h = b.extent_mm()
    board = _kv([
        (_t("report_pattern"), _t("report_pattern_value", cols=b.cols, rows=b.rows)),
        (_t("report_spacing"), _t("report_spacing_value", pitch=f"{b.spacing_mm:g}",
                                  row=f"{2 * b.spacing_mm:g}")),
        (_t("report_diameter"), f"{b.diameter_mm:g} mm"),
        (_t("report_polarity"), _t(f"report_polarity_{b.polarity}")
         if catalog.has(f"report_polarity_{b.polarity}") else _e(b.polarity)),
        (_t("report_extent"), f"{w:g} × {h:g} mm"),
    ])
    noise = result.options.get("noise") or {}
    method = _kv([
        (_t("report_method"), _choice("method", result.method)),
        (_t("report_lift"), _choice("lift", outcome.lift)),
        (_t("report_stations_used"), _e(", ".join(result.stations_used))),
        # the solve's noise replaces the camera RMS row (its camera σ is that number)
        (_t("report_noise_used"), _noise_used_html(result)) if getattr(result, "noise", None)
        else (_t("report_camera_rms"), _t("report_camera_rms_value",
                                          rms=_num(result.camera_rms_mm, 4))),
        (_t("report_noise"), _e(_noise_text(noise))),
    ])
    return (f"<div class='cols'><div><h2>{_t('report_board_title')}</h2>" + board +
            f"</div><div><h2>{_t('report_method_title')}</h2>" + method + "</div></div>")


def _choice(name: str, value: str | None) -> str:
    """A solve choice as its display name in the report's language, the value beside it (the
    name the CLI flag and the API take)."""
    code = choice_label_code(name, value or "")
    if not catalog.has(code):
        return _e(value)
    return f"{_t(code)} <span class='small mono'>{_e(value)}</span>"


def _noise_word(kind: str, key: str) -> str:
    """A noise group (camera, robot, touch) or source (estimated, prior) in the report's
    language; an unknown key as it is."""
    code = f"report_noise_{kind}_{key}"
    return catalog.render(code, lang=_LANG.get()) if catalog.has(code) else key


def _noise_text(noise: dict) -> str | None:
    """The noise settings (``{robot_mm: 0.01 | None, …}``; None: estimated from the data)."""
    lang = _LANG.get()
    parts = [catalog.render("report_noise_pair", {
        "group": _noise_word("group", k.removesuffix("_mm")),
        "value": _noise_word("source", "estimated") if v is None else f"{v:g} mm"}, lang)
        for k, v in noise.items()]
    return catalog.list_text(parts, lang) or None


def _noise_used_html(result) -> str | None:
    """The σ the solve used (``result.noise``): estimated from the residuals or the setting,
    plus the solver's sentence for each setting more than 2× off the data."""
    used = getattr(result, "noise", None)
    if not used:
        return _e(None)
    source = used.get("source") or {}
    groups = ("camera", "robot", "touch")
    srcs = {source.get(g, "prior") for g in groups}
    lang = _LANG.get()
    if len(srcs) == 1:  # the usual case: one word for all three
        text = catalog.render("report_noise_values_source", {
            "values": [catalog.render("report_noise_pair", {
                "group": _noise_word("group", g), "value": _num(used.get(f"{g}_mm"), 4)}, lang)
                for g in groups],
            "source": _noise_word("source", srcs.pop())}, lang)
    else:
        text = catalog.list_text([catalog.render("report_noise_value_source", {
            "group": _noise_word("group", g), "value": _num(used.get(f"{g}_mm"), 4),
            "source": _noise_word("source", source.get(g, "prior"))}, lang)
            for g in groups], lang)
    notes = [f"<br>{_diagnostic_text(d)}" for d in result.diagnostics
             if d.code in ("noise_robot_mismatch", "noise_touch_mismatch")]
    return f"<span class='small'>{_e(text)}{''.join(notes)}</span>"


def _touch_section(session: Session, result, outcome) -> str:
    checks = {c.get("corner"): c for c in outcome.touch_checks}
    base_by_label = {}
    for t in session.touches:
        label = t.corner or f"({t.circle[0]}, {t.circle[1]})"
        base_by_label[label] = t.base
    rows = []
    for tr in result.touch_residuals:
        chk = checks.get(tr.label, {})
        dev = chk.get("deviation_mm")
        ok = chk.get("ok", True)
        base = base_by_label.get(tr.label)
        rows.append(
            f"<tr><td>{_e(tr.label)}</td><td class='n'>{tr.index}</td>"
            f"<td class='n mono'>{_vec(base, 3) if base is not None else '—'}</td>"
            f"<td class='n mono'>{_vec(tr.residual_mm, 4)}</td>"
            f"<td class='n'>{tr.norm_mm:.4f}</td><td class='n'>{tr.weight:.2f}</td>"
            f"<td class='n{'' if ok else ' warn'}'>{_num(dev, 4)}</td></tr>")
    num = " class='n'"
    heads = "".join(f"<th{num if i else ''}>{_t(c)}</th>" for i, c in enumerate((
        "report_col_circle", "report_col_index", "report_col_touched_at", "report_col_residual",
        "report_col_residual_norm", "report_col_weight", "report_col_vs_board")))
    return (
        f"<h2>{_t('report_touches_title')}</h2><table class='grid'><tr>{heads}</tr>"
        + "".join(rows) + f"</table><p class='small'>{_t('report_touches_note')}</p>"
    )


def _diagnostics_section(result, outcome) -> str:
    items = []
    for d in result.diagnostics:
        mark = {"info": "i", "warning": "!", "error": "×"}.get(d.severity, "?")
        items.append(f"<li><span class='sev sev-{_e(d.severity)}'>{mark}</span>"
                     f"{_diagnostic_text(d)}</li>")
    for w in result.warnings:
        items.append(f"<li><span class='sev sev-warning'>!</span>{_e(w)}</li>")
    for s in list(outcome.stations) + list(outcome.verification_stations):
        for w in s.warning_items or s.warnings:
            items.append(f"<li><span class='sev sev-warning'>!</span>{_e(s.name)}: "
                         f"{_say(w)}</li>")
    for c in outcome.touch_check_findings():
        items.append(f"<li><span class='sev sev-warning'>!</span>{_say(c)}</li>")
    if not items:
        items.append(f"<li>{_t('report_no_findings')}</li>")
    return (f"<h2>{_t('report_diagnostics_title')}</h2><ul class='diag'>" + "".join(items) +
            "</ul>")


def _stations_section(session: Session, outcome) -> str:
    images = {s.name: s.image for s in list(session.stations) +
              list(session.verification_stations)}
    groups = [(_t("report_calibration_stations"), outcome.stations)]
    if outcome.verification_stations:
        groups.append((_t("report_verification_stations"), outcome.verification_stations))
    out = [f"<h2>{_t('report_stations_title')}</h2>"
           f"<p class='small'>{_t('report_stations_note')}</p>"]
    for title, analyses in groups:
        figs = []
        for a in analyses:
            img = images.get(a.name)
            det = a.detection
            cap = (f"<b>{_e(a.name)}</b> · TCP {_vec(a.tcp, 2)} mm<br>"
                   + _t("report_station_circles", found=a.circles_found,
                        total=len(a.centres_cam)))
            if det.rms_px is not None:
                cap += " · " + _t("report_grid_fit", rms=f"{det.rms_px:.3f}")
            cap += " · " + _t("report_cloud_valid", percent=f"{a.valid_fraction:.0%}")
            if not det.found:
                reason = catalog.render_item({"code": det.reason_code,
                                              "params": det.reason_params,
                                              "message": det.reason}, _LANG.get())
                cap += f"<br><span class='warn'>{_t('report_grid_not_found', reason=reason)}</span>"
            if img is None:
                figs.append(f"<figure><figcaption>{cap}</figcaption></figure>")
                continue
            jpg = station_thumbnail(img, det.centres_px if det.found else None, session.board)
            figs.append(f"<figure><img alt='{_t('report_station_alt', name=a.name)}' "
                        f"src='{_data_uri(jpg, 'image/jpeg')}'><figcaption>{cap}</figcaption>"
                        "</figure>")
        out.append(f"<h3>{title}</h3><div class='thumbs'>" + "".join(figs) + "</div>")
    return "".join(out)


def _points_table(points, tol: float) -> str:
    rows = "".join(
        f"<tr><td>{_e(p.station)} · {_e(p.label)}</td>"
        f"<td class='n mono'>{_vec(p.error_mm, 4)}</td>"
        f"<td class='n{'' if p.norm_mm <= tol else ' warn'}'>{p.norm_mm:.4f}</td></tr>"
        for p in points)
    return (f"<table class='grid pts'><tr><th>{_t('report_col_station_circle')}</th>"
            f"<th class='n'>{_t('report_col_error')}</th>"
            f"<th class='n'>{_t('report_col_error_norm')}</th></tr>" + rows + "</table>")


def _verification_section(verification) -> str:
    if verification is None:
        return f"<h2>{_t('report_verification_title')}</h2>" + _verdict(None)
    pts = verification.points
    half = (len(pts) + 1) // 2
    tol = verification.tolerance_mm
    tables = ("<div class='cols'><div>" + _points_table(pts[:half], tol) + "</div><div>" +
              (_points_table(pts[half:], tol) if pts[half:] else "") + "</div></div>")
    return (
        f"<h2>{_t('report_verification_title')}</h2>" + _verdict(verification) +
        f"<p class='small'>{_t('report_verification_note')}</p>" +
        error_bar_chart(verification) + error_vector_plot(verification) + tables
    )


def build_report_html(outcome, session: Session, *, created: datetime | None = None,
                      source: str | None = None, lang: str = "en") -> str:
    """The report of one solved session as a self-contained HTML document (str).

    Parameters
    ----------
    outcome : CalibrationOutcome
        From :func:`calib_core.pipeline.calibrate` on ``session``.
    session : Session
        Gives board, meta (robot_id, camera_id, operator) and the station images.
    created : datetime, optional
        Report date (default now, UTC).
    source : str, optional
        Where the session came from (bundle path), printed in the header.
    lang : str
        The operator's language (``en``, ``zh-CN``; others fall back to English).
    """
    lang = catalog.normalize_lang(lang)
    token = _LANG.set(lang)
    try:
        return _build(outcome, session, created, source, lang)
    finally:
        _LANG.reset(token)


def _build(outcome, session: Session, created: datetime | None, source: str | None,
           lang: str) -> str:
    result = outcome.result
    created = created or datetime.now(UTC)
    meta = session.meta or {}
    date = created.astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = _kv([
        (_t("report_date"), _e(date)),
        (_t("report_software"), f"gantrycal {_e(__version__)}"),
        (_t("report_robot"), _e(meta.get("robot_id"))),
        (_t("report_camera"), _e(meta.get("camera_id"))),
        (_t("report_operator"), _e(meta.get("operator"))),
        *([(_t("report_session_created"), _e(meta.get("created")))]
          if meta.get("created") else []),
        *([(_t("report_session"), _e(source))] if source else []),
    ])
    title = _t("report_title", robot=meta.get("robot_id") or catalog.render(
        "report_robot_default", lang=lang))
    body = [
        f"<h1>{title}</h1><p class='sub'>{_t('report_subtitle')}</p>",
        "<div class='cols head'><div>" + header + "</div><div>" + _verdict(outcome.verification) +
        "</div></div>",
        _result_section(result),
        _setup_section(session, result, outcome),
        "<section class='page'>" + _touch_section(session, result, outcome) +
        _diagnostics_section(result, outcome) + "</section>",
        # the stations get a page of their own: diagnostics grew (consistency, noise) and
        # thumbnails split across a page break read as missing stations
        "<section class='page'>" + _stations_section(session, outcome) + "</section>",
        "<section class='page'>" + _verification_section(outcome.verification) + "</section>",
        f"<footer>{_t('report_footer', version=__version__, date=date)}</footer>",
    ]
    return (f"<!DOCTYPE html>\n<html lang='{lang}'><head><meta charset='utf-8'>"
            f"<title>{title}</title><style>{_CSS}</style></head><body>"
            + "\n".join(body) + "</body></html>\n")


# --------------------------------------------------------------------------------------------
# PDF


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or None."""
    env = os.environ.get("GANTRYCAL_CHROMIUM")
    if env and Path(env).is_file():
        return env
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


def html_to_pdf(html_text: str, *, chromium: str | None = None,
                timeout_s: float = PDF_TIMEOUT_S, created: datetime | None = None) -> bytes:
    """Print an HTML document to PDF bytes with headless Chromium (page size from CSS @page).

    ``created`` (UTC) replaces the print time Chromium writes as the PDF's ``CreationDate`` and
    ``ModDate`` (see :func:`pdf_dated`), and the tagged tables' node ids are renumbered
    (:func:`stable_node_ids`): the same report prints to the same bytes every time.

    Raises
    ------
    PdfRendererMissingError
        No Chromium found.
    PdfRenderError
        Chromium failed or timed out.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise PdfRendererMissingError(message_code="err_pdf_no_chromium",
                                      hint_code="hint_pdf_no_chromium",
                                      hint_params={"command": "apt-get install chromium"})
    with tempfile.TemporaryDirectory(prefix="gantrycal-pdf-") as tmp:
        src = Path(tmp) / "report.html"
        out = Path(tmp) / "report.pdf"
        src.write_text(html_text, encoding="utf-8")
        cmd = [
            exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-extensions",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={tmp}/profile",
            "--no-pdf-header-footer", "--print-to-pdf-no-header",
            f"--print-to-pdf={out}", src.as_uri(),
        ]
        try:
            proc = subprocess.run(cmd, capture_output=True, timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired:
            raise PdfRenderError(message_code="err_pdf_timeout",
                                 params={"seconds": f"{timeout_s:.0f}"},
                                 hint_code="hint_pdf_write_html") from None
        if not out.is_file() or out.stat().st_size == 0:
            tail = proc.stderr.decode("utf-8", "replace").strip().splitlines()[-3:]
            said = {"hint_code": "hint_pdf_chromium_said",
                    "hint_params": {"output": "; ".join(tail)}} if tail else \
                {"hint_code": "hint_pdf_run_by_hand"}
            raise PdfRenderError(message_code="err_pdf_no_output",
                                 params={"status": str(proc.returncode)}, **said)
        return pdf_dated(stable_node_ids(out.read_bytes()), created)


_PDF_NODE_ID = re.compile(rb"\(node([0-9]{8})\)")


def stable_node_ids(pdf: bytes) -> bytes:
    """``pdf`` with the structure ids of its tagged tables (``/ID (node00000016)``, named
    again in ``/Headers``) numbered in order of appearance: Chromium takes them from the
    page's DOM node ids, which differ by a few between two prints of the same HTML. Same
    length, so the cross-reference offsets stay right."""
    ids: dict[bytes, int] = {}

    def sub(m: re.Match) -> bytes:
        return b"(node%08d)" % ids.setdefault(m.group(1), len(ids) + 1)

    return _PDF_NODE_ID.sub(sub, pdf)


_PDF_DATE = re.compile(rb"/(CreationDate|ModDate) \(D:[0-9]{14}[^)]{0,8}\)")


def pdf_dated(pdf: bytes, created: datetime | None) -> bytes:
    """``pdf`` with its info dates (``/CreationDate``, ``/ModDate``) set to ``created``.

    Chromium's PDF (Skia) carries no other time and no random document id. The new entry is
    padded with spaces to the old one's length, so the cross-reference offsets stay right.
    ``created`` None: unchanged.
    """
    if created is None:
        return pdf
    stamp = created.astimezone(UTC).strftime("D:%Y%m%d%H%M%S+00'00'").encode()

    def sub(m: re.Match) -> bytes:
        new = b"/" + m.group(1) + b" (" + stamp + b")"
        old = m.group(0)
        return new.ljust(len(old)) if len(new) <= len(old) else old

    return _PDF_DATE.sub(sub, pdf)


def write_report(outcome, session: Session, path: str | Path, *,
                 created: datetime | None = None, source: str | None = None,
                 lang: str = "en") -> Path:
    """Write the report as ``.html`` or ``.pdf`` (by suffix); returns the path.

    Raises
    ------
    InvalidInputError
        A suffix other than .html/.htm/.pdf.
    PdfRendererMissingError, PdfRenderError
        PDF asked for and Chromium missing or failing.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".html", ".htm", ".pdf"):
        raise InvalidInputError(message_code="err_report_suffix", params={"name": repr(p.name)},
                                hint_code="hint_report_suffix", field="out")
    text = build_report_html(outcome, session, created=created, source=source, lang=lang)
    p.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".pdf":
        p.write_bytes(html_to_pdf(text, created=created))
    else:
        p.write_text(text, encoding="utf-8")
    return p

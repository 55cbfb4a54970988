/* Board drawings as inline SVG: the printed circle grid with corners A–D, and detected
 * centres over a captured image. Everything about the board comes from the server's
 * ``board_geometry`` (session view; calib_core/board.py Board.drawing_geometry): circle
 * centres in board-frame mm (point-index order), diameter, which index is each corner, the
 * printed outline, polarity. No position, corner or spacing formula here. Looking at the
 * printed face (z towards the viewer), board x points right and board y up. */
"use strict";

const Board = (() => {
  const NS = "http://www.w3.org/2000/svg";
  // the outline's longer side in SVG units: the CSS sizes labels, rings and strokes in these
  // units, so every board (2×2 to 64×64, any spacing) draws at the same visual scale
  const VIEW = 150;
  const LABEL_GAP = 10; // corner letter beside its circle, outside the outline (SVG units)
  const PAD = 22; // room around the outline for the letters and the axis labels

  function esc(s) {
    return String(s).replace(/[&<>"]/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[ch]);
  }

  /** SVG markup of the board ``g`` (board_geometry); ``marks`` = {A: "ok"|"warn"|"stale"|"todo"},
   * ``highlight`` a corner. */
  function svg(g, { highlight = null, marks = {}, title = "" } = {}) {
    const o = g.outline_mm;
    const k = VIEW / Math.max(o.x_max - o.x_min, o.y_max - o.y_min); // SVG units per mm
    const w = (o.x_max - o.x_min) * k, hgt = (o.y_max - o.y_min) * k;
    // board mm → SVG: x right, y up on the face (screen y down)
    const X = (x) => PAD + (x - o.x_min) * k, Y = (y) => PAD + (o.y_max - y) * k;
    const r = (g.diameter_mm / 2) * k;
    const dark = g.polarity !== "light_on_dark";
    const inv = dark ? "" : " inverse";
    const parts = [];
    parts.push(`<svg xmlns="${NS}" class="board-svg" viewBox="0 0 ${w + 2 * PAD} ${hgt + 2 * PAD}" role="img" aria-label="${esc(title)}">`);
    parts.push(`<rect x="${PAD}" y="${PAD}" width="${w}" height="${hgt}" rx="3" class="board-sheet${inv}"/>`);
    g.centres_mm.forEach(([x, y], i) => {
      parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${r}" class="board-dot${inv}" data-index="${i}"/>`);
    });
    const midX = (o.x_min + o.x_max) / 2;
    for (const c of g.corners) {
      const [x, y] = c.centre_mm;
      const k0 = c.name, mark = marks[k0] || "todo", hi = highlight === k0;
      // the letter beside its circle's row, outside the outline on the corner's side
      const left = x < midX;
      const lx = left ? PAD - LABEL_GAP : PAD + w + LABEL_GAP;
      if (hi) parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${Math.max(2 * r, 7)}" class="corner-pulse"/>`);
      parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${r + 1.6}" class="corner-ring ${mark}${hi ? " hi" : ""}" data-corner="${k0}" data-index="${c.index}"/>`);
      parts.push(`<text x="${lx}" y="${Y(y)}" class="corner-label ${mark}${hi ? " hi" : ""}" text-anchor="middle" dominant-baseline="middle" data-corner-label="${k0}">${k0}</text>`);
    }
    // the board frame's origin (circle A's centre): +x right, +y up
    const [ax, ay] = [X(0), Y(0)];
    const L = Math.min(26, 0.45 * Math.min(w, hgt));
    parts.push(`<g class="axis"><line x1="${ax}" y1="${ay}" x2="${ax + L}" y2="${ay}"/><path d="M${ax + L} ${ay} l-3 -2 v4 z"/>`
      + `<text x="${ax + L + 3}" y="${ay + 1}" dominant-baseline="middle">x</text></g>`);
    parts.push(`<g class="axis"><line x1="${ax}" y1="${ay}" x2="${ax}" y2="${ay - L}"/><path d="M${ax} ${ay - L} l-2 3 h4 z"/>`
      + `<text x="${ax + 2}" y="${ay - L - 3}">y</text></g>`);
    parts.push("</svg>");
    return parts.join("");
  }

  /** SVG overlay (image pixel coordinates) of detected centres, corners labelled from ``g``
   * (board_geometry); ``holes`` (indices) are circles found in the image without a valid 3D
   * point: drawn red, dashed. */
  function detectionSvg(g, detection, width, height, holes = []) {
    const parts = [`<svg xmlns="${NS}" class="det-svg" viewBox="0 0 ${width} ${height}" preserveAspectRatio="none">`];
    const pts = (detection && detection.centres_px) || [];
    const corner = {};
    for (const c of (g && g.corners) || []) corner[c.index] = c.name;
    const r = Math.max(3, (detection && detection.diameter_px ? detection.diameter_px / 2 : 6));
    const hole = new Set(holes || []);
    pts.forEach((p, i) => {
      if (!p) return;
      const [u, v] = p;
      parts.push(`<circle cx="${u}" cy="${v}" r="${hole.has(i) ? r * 1.4 : r}" class="${hole.has(i) ? "det-hole" : "det-ring"}"/>`);
      parts.push(`<line x1="${u - r / 2}" y1="${v}" x2="${u + r / 2}" y2="${v}" class="det-cross"/>`
        + `<line x1="${u}" y1="${v - r / 2}" x2="${u}" y2="${v + r / 2}" class="det-cross"/>`);
      if (corner[i]) parts.push(`<text x="${u + r + 3}" y="${v - r - 2}" class="det-label">${corner[i]}</text>`);
    });
    parts.push("</svg>");
    return parts.join("");
  }

  return { svg, detectionSvg };
})();

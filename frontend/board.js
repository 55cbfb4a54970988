/* Board drawings as inline SVG: the printed circle grid with corners A–D, and detected
 * centres over a captured image. Board frame as in calib_core/board.py: origin at circle A
 * (row 0, col 0), x along a row, y along increasing rows, z out of the printed face — so,
 * looking at the face, x points right and y up. */
"use strict";

const Board = (() => {
  const NS = "http://www.w3.org/2000/svg";

  function cornerRowCol(board, corner) {
    return { A: [0, 0], B: [0, board.cols - 1], C: [board.rows - 1, 0],
             D: [board.rows - 1, board.cols - 1] }[corner];
  }

  function cornerIndex(board, corner) {
    const [r, c] = cornerRowCol(board, corner);
    return r * board.cols + c;
  }

  function pointMm(board, r, c) {
    return [(2 * c + (r % 2)) * board.spacing_mm, r * board.spacing_mm];
  }

  function esc(s) {
    return String(s).replace(/[&<>"]/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[ch]);
  }

  /** SVG markup of the board; ``marks`` = {A: "ok"|"warn"|"stale"|"todo"}, ``highlight`` a corner. */
  function svg(board, { highlight = null, marks = {}, title = "" } = {}) {
    const s = board.spacing_mm, d = board.diameter_mm;
    const w = (2 * (board.cols - 1) + 1) * s, h = (board.rows - 1) * s;
    const pad = 3 * s;
    // y up on the face: screen y = h − board y
    const X = (x) => x + pad, Y = (y) => h - y + pad;
    const dark = board.polarity !== "light_on_dark";
    const parts = [];
    parts.push(`<svg xmlns="${NS}" class="board-svg" viewBox="0 0 ${w + 2 * pad} ${h + 2 * pad}" role="img" aria-label="${esc(title)}">`);
    parts.push(`<rect x="${pad - 1.2 * s}" y="${pad - 1.2 * s}" width="${w + 2.4 * s}" height="${h + 2.4 * s}" rx="3" class="board-sheet ${dark ? "" : "inverse"}"/>`);
    for (let r = 0; r < board.rows; r++) {
      for (let c = 0; c < board.cols; c++) {
        const [x, y] = pointMm(board, r, c);
        parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${d / 2}" class="board-dot ${dark ? "" : "inverse"}"/>`);
      }
    }
    for (const k of ["A", "B", "C", "D"]) {
      const [r, c] = cornerRowCol(board, k);
      const [x, y] = pointMm(board, r, c);
      const mark = marks[k] || "todo";
      const hi = highlight === k;
      // label outside the grid, on the side of its corner
      const lx = X(x) + (c === 0 ? -1.9 * s : 1.9 * s);
      const ly = Y(y) + (r === 0 ? 1.9 * s : -1.6 * s);
      if (hi) parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${d}" class="corner-pulse"/>`);
      parts.push(`<circle cx="${X(x)}" cy="${Y(y)}" r="${d / 2 + 1.6}" class="corner-ring ${mark}${hi ? " hi" : ""}" data-corner="${k}"/>`);
      parts.push(`<text x="${lx}" y="${ly}" class="corner-label ${mark}${hi ? " hi" : ""}" text-anchor="middle" dominant-baseline="middle">${k}</text>`);
    }
    // origin arrows at A: +x right, +y up
    const [ax, ay] = [X(0), Y(0)];
    const L = 2.2 * s;
    parts.push(`<g class="axis"><line x1="${ax}" y1="${ay}" x2="${ax + L}" y2="${ay}"/><path d="M${ax + L} ${ay} l-3 -2 v4 z"/>`
      + `<text x="${ax + L + 3}" y="${ay + 1}" dominant-baseline="middle">x</text></g>`);
    parts.push(`<g class="axis"><line x1="${ax}" y1="${ay}" x2="${ax}" y2="${ay - L}"/><path d="M${ax} ${ay - L} l-2 3 h4 z"/>`
      + `<text x="${ax + 2}" y="${ay - L - 3}">y</text></g>`);
    parts.push("</svg>");
    return parts.join("");
  }

  /** SVG overlay (image pixel coordinates) of detected centres, corners labelled; ``holes``
   * (indices) are circles found in the image without a valid 3D point: drawn red, dashed. */
  function detectionSvg(board, detection, width, height, holes = []) {
    const parts = [`<svg xmlns="${NS}" class="det-svg" viewBox="0 0 ${width} ${height}" preserveAspectRatio="none">`];
    const pts = (detection && detection.centres_px) || [];
    const corner = {};
    for (const k of ["A", "B", "C", "D"]) corner[cornerIndex(board, k)] = k;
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

  return { svg, detectionSvg, cornerIndex, cornerRowCol };
})();

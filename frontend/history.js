/* Calibration history per robot/camera pair: the active mark, compare two, roll back.
 * GET /calibrations (newest first), GET /calibrations/{id}, POST /calibrations/{id}/activate. */
"use strict";

const History = (() => {
  // a calibration does not store its working distance: the comparison states the one it uses
  const COMPARE_DISTANCE_MM = 450;
  const picked = new Set();
  let compared = null; // {a, b, text}

  const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  const f = (x, d = 3) => (x == null || !Number.isFinite(Number(x)) ? "—" : Number(x).toFixed(d));

  function pairs(list) {
    const out = new Map();
    for (const c of list) {
      const k = `${c.robot_id}\u0000${c.camera_id}`;
      if (!out.has(k)) out.set(k, []);
      out.get(k).push(c);
    }
    return [...out.values()];
  }

  async function render() {
    const box = document.getElementById("history-list");
    let list;
    try { list = await Api.get("/calibrations"); } catch (e) { showError(e); return; }
    if (!list.length) { box.innerHTML = `<p class="muted">${esc(t("history.none"))}</p>`; return; }
    box.innerHTML = pairs(list).map((cals) => {
      const { robot_id: robot, camera_id: camera } = cals[0];
      const rows = cals.map((c) => {
        const v = c.verification || {};
        return `<tr class="${c.active ? "selected" : ""}" data-cal="${c.id}">
          <td><input type="checkbox" class="pick" data-action="history-pick" data-id="${c.id}" ${picked.has(c.id) ? "checked" : ""} aria-label="${esc(t("history.compare"))} #${c.id}"></td>
          <td class="mono">#${c.id}</td><td>${esc(c.name || "—")}</td>
          <td>${esc(new Date(c.accepted_at * 1000).toLocaleString(I18n.lang))}</td><td>${esc(c.accepted_by || "—")}</td>
          <td>${esc(t("verify.summary_short", { mean: f(v.mean_mm), max: f(v.max_mm) }))}</td>
          <td>${c.active ? `<span class="badge active" data-testid="active">${esc(t("history.active"))}</span>`
            : `<button class="btn warn-btn" data-action="history-activate" data-id="${c.id}" data-robot="${esc(robot)}" data-camera="${esc(camera)}">${esc(t("history.activate"))}</button>`}</td>
          <td>${c.session_id ? `<a class="btn" href="${Api.base}/sessions/${esc(c.session_id)}/report" target="_blank">${esc(t("history.report"))}</a>` : ""}</td></tr>`;
      }).join("");
      return `<section class="card history-pair"><h2>${esc(t("history.pair", { robot, camera }))}</h2>
        <table class="table wrap-table"><thead><tr><th></th><th>${esc(t("history.id"))}</th><th>${esc(t("history.name"))}</th><th>${esc(t("history.when"))}</th>
        <th>${esc(t("history.by"))}</th><th>${esc(t("history.verification"))}</th><th></th><th></th></tr></thead><tbody>${rows}</tbody></table></section>`;
    }).join("") + `<div class="actions compare"><button class="btn primary" data-action="history-compare" ${picked.size === 2 ? "" : "disabled"}>${esc(t("history.compare"))}</button>
      <span class="muted">${esc(picked.size === 2 ? "" : t("history.compare_pick"))}</span></div>
      ${compared ? `<p class="note" data-testid="compare-result">${esc(compared)}</p>` : ""}`;
  }

  /** Rotation angle (deg) and translation difference (mm) between two cam2tool, and how far a
   * point on the optical axis at the working distance moves from one to the other. */
  function difference(A, B, distance) {
    const R = (M) => M.slice(0, 3).map((r) => r.slice(0, 3));
    const Ra = R(A), Rb = R(B);
    let tr = 0;
    for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) tr += Ra[j][i] * Rb[j][i];
    const deg = Math.acos(Math.max(-1, Math.min(1, (tr - 1) / 2))) * 180 / Math.PI;
    const dt = [0, 1, 2].map((i) => B[i][3] - A[i][3]);
    const p = (M) => [0, 1, 2].map((i) => M[i][2] * distance + M[i][3]);
    const pa = p(A), pb = p(B);
    const e = Math.hypot(...pa.map((x, i) => pb[i] - x));
    return { deg, dt, mm: Math.hypot(...dt), e };
  }

  async function compare() {
    const [a, b] = [...picked].sort((x, y) => x - y);
    const [A, B] = await Promise.all([Api.get(`/calibrations/${a}`), Api.get(`/calibrations/${b}`)]);
    const d = COMPARE_DISTANCE_MM;
    const r = difference(A.cam2tool, B.cam2tool, d);
    compared = t("history.compare_result", { a, b, deg: f(r.deg, 4), mm: f(r.mm, 3), dx: f(r.dt[0], 3), dy: f(r.dt[1], 3), dz: f(r.dt[2], 3), d: f(d, 0), e: f(r.e, 3) });
  }

  return {
    render,
    difference,
    actions: {
      "history-pick": (d) => { const id = Number(d.id); if (picked.has(id)) picked.delete(id); else picked.add(id); while (picked.size > 2) picked.delete([...picked][0]); compared = null; render(); },
      "history-compare": async (d, b) => { await run(compare, b); render(); },
      "history-activate": async (d, b) => {
        if (!(await confirmDialog(t("history.confirm_activate", { id: d.id, robot: d.robot, camera: d.camera }), t("history.activate")))) return;
        const r = await run(() => Api.post(`/calibrations/${d.id}/activate`, {}), b);
        if (r) render();
      },
    },
  };
})();

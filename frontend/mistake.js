/* gantrycal wizard: the "numbers disagree" block. The server's gross-mistake analysis
 * (session.consistency, calib_core/consistency.py) as one sentence in the operator's language,
 * the largest disagreements, and the one-click fix when the server offers one
 * (POST .../fixes/{code}/apply). Self-contained: its own element (#mistake-box), its own
 * listener; app.js calls Mistake.render(session) and Mistake.wire({...}) once. */
"use strict";

const Mistake = (() => {
  const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  let hooks = null;

  function render(s) {
    const box = document.getElementById("mistake-box");
    if (!box) return;
    const c = s && s.consistency;
    if (!c || c.consistent) {
      box.hidden = true;
      box.innerHTML = "";
      box.dataset.code = "";
      return;
    }
    const say = (o) => I18n.say(o);
    const hint = c.finding ? I18n.sayAll(c.finding.hint_items) : "";
    const worst = (c.disagreements || []).map((p) => `<li>${esc(p.item ? say(p.item) : p.message)}</li>`).join("");
    const fix = c.fix
      ? `<button class="btn primary" id="mistake-apply" data-url="${esc(c.fix.apply.url)}">${esc(I18n.t("mistake.apply"))}: ${esc(say(c.fix.label))}</button>`
      : `<p class="mistake-nofix">${esc(I18n.t("mistake.no_fix"))}</p>`;
    box.dataset.code = c.code;
    box.innerHTML = `<div class="mistake-title">⚠ ${esc(I18n.t("mistake.title"))}</div>
      <p class="mistake-sentence" id="mistake-sentence">${esc(say(c))}</p>
      ${hint ? `<p class="mistake-hint">${esc(I18n.t("common.hint"))}: ${esc(hint)}</p>` : ""}
      ${worst ? `<details class="mistake-worst"><summary>${esc(I18n.t("mistake.worst"))}</summary><ul>${worst}</ul></details>` : ""}
      <div class="row">${fix}</div>`;
    box.hidden = false;
  }

  /** ``session()`` the current session, ``run(fn, button)`` the wizard's busy/error wrapper,
   * ``afterWrite(reply)`` its reply handler. */
  function wire(h) {
    hooks = h;
    const box = document.getElementById("mistake-box");
    if (!box) return;
    box.addEventListener("click", async (ev) => {
      const b = ev.target.closest("#mistake-apply");
      if (!b || b.disabled) return;
      ev.preventDefault();
      const s = hooks.session();
      const path = b.dataset.url.replace(/^\/api\/v1/, "");
      const reply = await hooks.run(() => Api.post(path, {}, { ifMatch: s.revision }), b);
      if (reply) hooks.afterWrite(reply);
    });
  }

  return { render, wire };
})();

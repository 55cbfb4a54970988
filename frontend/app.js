/* The guided wizard. State comes from the API (GET /sessions/{id}) and the live event stream
 * (/events); every render is a function of that state. No build step, no outside requests. */
"use strict";

/* The corner and station names, the suggested move and the step list are the server's
 * (GET /options: calib_core.board/plan/verify, backend/workflow); not mirrored here. */
const serverList = (key) => (S.options && S.options[key]) || [];
const corners = () => serverList("corners");
const requiredStations = () => serverList("required_stations");
const verifyStations = () => serverList("verification_stations");
const suggestedMoveMm = () => S.options && S.options.suggested_move_mm;
/** The step bar's steps: the session's (steps_view), else the server's list. */
const wizardSteps = (s) => (s && s.steps ? s.steps.map((x) => x.step) : serverList("steps"));

const S = {
  health: null, options: null, sim: null, session: null, sessionId: null, view: "wizard",
  step: null, // step chosen by the operator (null: follow the session)
  corner: null, station: null, vstation: null,
  robotTcp: null, lastReply: null, busy: false, inputs: {}, upload: { image: null, cloud: null },
  es: null, live: "off", calibration: null, open: {},
  plan: null, // GET /next_move: the session's plan, the next station, PLC status
  failed: {}, // phase → the last refused capture {name, url, body}
  lastCaptured: {}, // phase → name of the station captured last
  jogStep: 10,
};

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
const h = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
const num = (x, d = 3) => (x == null || !Number.isFinite(Number(x)) ? "—" : Number(x).toFixed(d));
const vec = (v, d = 2) => (Array.isArray(v) ? v.map((x) => num(x, d)).join(", ") : "—");
const pct = (x) => (x == null ? "—" : `${(100 * x).toFixed(0)} %`);
const isSim = () => S.health && S.health.source === "sim";

// ------------------------------------------------------------------ session facts

function freshCorners(touches) {
  return corners().filter((c) => touches && touches[c] && !touches[c].stale);
}
function freshStations(list) { return (list || []).filter((s) => !s.stale); }
function stationByName(list, name) { return (list || []).find((s) => s.name === name); }
function verif(s) { return (s && s.verification) || {}; }

/** The step bar as the server decides it (session view: ``current_step``, ``steps`` with
 * ``status`` + ``reason``, ``allowed_events``; backend/workflow.py steps_view): not mirrored. */
function stepOf(s, step) { return ((s && s.steps) || []).find((x) => x.step === step) || {}; }
function stepStatus(step, s) {
  if (!s) return step === "setup" ? "current" : "blocked";
  return stepOf(s, step).status || "blocked";
}
function stepReason(step, s) { return s ? stepOf(s, step).reason || null : null; }
/** The session's state allows one of these events (the server's ``allowed_events``). */
function allows(s, ...events) { return !!s && (s.allowed_events || []).some((e) => events.includes(e)); }

/** The plan still has stations to capture before the solve (the server says so; GET
 * next_move says which one and where). */
function planPending(s = S.session) {
  const p = S.plan;
  return !!(s && p && !p.done && !p.error && p.station && currentStep(s) === "capture");
}

function currentStep(s) { return s ? s.current_step || "setup" : "setup"; }

function shownStep() { return S.step || currentStep(S.session); }

// ------------------------------------------------------------------ the instruction

function flaggedCorners(phase) {
  return touchChecks(phase).filter((c) => !c.ok).map((c) => c.corner);
}

function instructionText(s) {
  if (!s) return t("na.setup");
  // the numbers disagree and the server offers the fix: the action bar's button applies it
  if (s.next_action && s.next_action.code === "fix_mistake" && s.consistency && s.consistency.fix) return t("na.fix_mistake_first", { fix: say(s.consistency.fix.label) });
  // a touch step on screen with a flagged corner: the button re-touches it, the sentence says so
  const shown = shownStep();
  if (shown === "touch" || shown === "vtouch") {
    const a = nextAction(s, shown);
    const bad = flaggedCorners(shown === "touch" ? "calibration" : "verification");
    if (a.data && bad.includes(a.data.corner)) return t("na.retouch", { corner: a.data.corner });
  }
  // a flagged corner before the first capture: the action bar's button re-touches it
  const flagged = flaggedCorners("calibration");
  if (currentStep(s) === "capture" && flagged.length && !freshStations(s.stations).length) return t("na.retouch", { corner: flagged[0] });
  if (planPending(s)) {
    const p = S.plan;
    return t(!p.tcp ? "na.plan_p0" : p.auto_capture === false ? "na.plan_station_upload" : "na.plan_station", { station: p.station, i: p.index, n: p.total, tcp: vec(p.tcp, 1) });
  }
  const step = currentStep(s);
  if (step === "touch" || step === "capture") {
    const bad = flaggedCorners("calibration");
    if (bad.length && freshCorners(s.touches).length === 4) return t("na.retouch", { corner: bad[0] });
  }
  // the server's next_action carries its sentence code and params: rendered in either language
  return say(s.next_action || {}, "na");
}

// ------------------------------------------------------------------ the action bar

/** The one next step as a button: ``{key, label, action, data, disabled}``; ``key`` goes to
 * ``data-next-action`` (tests and kiosk scripts press it). */
function nextAction(s, shown) {
  const go = (step, label) => ({ key: `goto-${step}`, label: label || `${t("common.continue")}${I18n.colon()}${t(`step.${step}`)} →`, action: "goto", data: { step } });
  if (!s) return shown === "setup" ? { key: "create", label: t("setup.start"), action: "create" } : go("setup");
  if (s.state === "accepted") {
    return shown === "accept" ? { key: "new-session", label: t("sessions.new"), action: "new-session" } : go("accept");
  }
  const cur = currentStep(s);
  const touchNext = (phase, step) => {
    const fresh = freshCorners(touchSet(phase));
    const bad = flaggedCorners(phase);
    const picked = S.corner && corners().includes(S.corner) && shown === step ? S.corner : null;
    const corner = picked || corners().find((c) => !fresh.includes(c)) || bad[0];
    if (!corner) return null;
    return { key: `touch-${corner}`, label: t(fresh.includes(corner) ? "touch.again_corner" : "touch.record_corner", { corner }), action: "touch-robot", data: { phase, corner } };
  };
  const noStations = !freshStations(s.stations).length;
  // the numbers disagree (mistake.js shows why): its one-click fix is the next step, if any
  if (s.next_action && s.next_action.code === "fix_mistake" && s.consistency && s.consistency.fix) {
    return { key: "fix-mistake", label: `${t("mistake.apply")}: ${say(s.consistency.fix.label)}`, action: "fix-mistake" };
  }
  // a flagged corner is the next thing to fix, wherever the operator looks before capturing
  if ((shown === "touch" || (cur === "capture" && noStations)) && flaggedCorners("calibration").length) return touchNext("calibration", "touch");
  if (shown === "vtouch" && flaggedCorners("verification").length) return touchNext("verification", "vtouch");
  if (shown === cur) {
    switch (cur) {
      case "touch": return touchNext("calibration", "touch") || go("capture");
      case "capture": return captureAction("calibration", planPending(s) ? S.plan.station : nextRequired(), planPending(s) ? S.plan.tcp : null);
      case "solve": return { key: "solve", label: t("solve.solve"), action: "solve" };
      case "vtouch": return touchNext("verification", "vtouch") || go("vcapture");
      case "vcapture": return captureAction("verification", nextVerifyName());
      case "verify":
        if (stepStatus("verify", s) === "failed") return go("vtouch", t("verify.retouch"));
        return { key: "verify", label: t("verify.verify"), action: "verify" };
      case "accept": return { key: "accept", label: t("accept.accept"), action: "accept" };
    }
  }
  if (shown === "solve" && cur === "vtouch") return go("vtouch", `${t("solve.to_verification")} →`);
  if (shown === "verify" && cur === "accept") return go("accept", `${t("verify.to_accept")} →`);
  return go(cur);
}

function nextRequired() {
  const have = freshStations(S.session.stations).map((x) => x.name);
  return requiredStations().find((n) => !have.includes(n)) || nextExtraName("calibration");
}
function nextVerifyName() {
  const have = freshStations(verif(S.session).stations).map((x) => x.name);
  return verifyStations().find((n) => !have.includes(n)) || nextExtraName("verification");
}

/** Capturing ``name``: on the simulator the gantry goes there first (for a plan station by
 * pushing its TCP as the PLC does — the server captures on arrival); upload: choose files. */
function captureAction(phase, name, planTcp = null) {
  const src = S.health && S.health.source;
  if (src === "upload") return { key: `upload-${name}`, label: t("capture.upload", { station: name }), action: "upload-station", data: { phase, name }, disabled: !(S.upload.image && S.upload.cloud) };
  if (src === "sim" && phase === "calibration" && planTcp) {
    return { key: `plc-${name}`, label: t("sim.plc", { station: name }), action: "plc-sim", data: { name, tcp: JSON.stringify(planTcp) } };
  }
  if (src === "sim") {
    const target = simTarget(phase, name);
    return { key: `capture-${name}`, label: t("sim.capture", { station: name }), action: "sim-capture", data: { phase, name, tcp: JSON.stringify(target) } };
  }
  return { key: `capture-${name}`, label: t("capture.capture", { station: name }), action: "capture", data: { phase, name } };
}

function actionBarHtml(s, shown) {
  const a = nextAction(s, shown);
  const data = Object.entries(a.data || {}).map(([k, v]) => `data-${k}="${h(v)}"`).join(" ");
  const waiting = S.plan && S.plan.status && ["settling", "capturing"].includes(S.plan.status) && a.action === "plc-sim";
  return `<button class="btn primary big next-btn" id="next-btn" data-next-action="${h(a.key)}" data-action="${h(a.action)}" ${data} ${a.disabled || waiting ? "disabled" : ""}>${waiting ? `<span class="spinner"></span>` : ""}${h(a.label)}</button>`;
}

// ------------------------------------------------------------------ errors: one place

function showError(err) {
  const box = $("#error-box");
  let message, hint = "";
  if (err instanceof Api.ApiError) {
    if (err.code === "network") {
      message = t("err.network");
      hint = t("err.network_hint");
    } else {
      const body = err.body || {};
      const translated = I18n.lang !== "en" && I18n.has(`err.${err.code}`) ? t(`err.${err.code}`) : null;
      // the message as a sentence: the server's message_code + params, else a template for the
      // code filled from the body's fields; the English message when neither fits
      let text = say({ message_code: body.message_code || `err_${err.code}`, params: body.message_code ? body.params : body, message: err.message });
      // an invalid bundle: the first line from its code, then one "- path: problem" line per
      // problem from the problem's own code + params (its English message when it has none)
      if (Array.isArray(body.problems) && body.message_code && I18n.has(`msg.${body.message_code}`)) {
        text += "\n" + body.problems.map((p) => (p.item ? `- ${say(p.item)}` : `- ${p.path || t("msg.bundle_top_level")}${I18n.colon()}${say(p)}`)).join("\n");
      }
      // the code's title before the sentence, unless the sentence already says it
      message = translated && !text.includes(translated) ? `${translated} — ${text}` : text;
      if (body.image_url) { // a refused capture: show what the camera saw
        const phase = body.image_url.includes("phase=verification") ? "verification" : "calibration";
        S.failed[phase] = { name: body.station, url: `${body.image_url}&t=${Date.now()}`, body };
        setTimeout(render, 0);
      }
      hint = (body.hint_items && I18n.sayAll(body.hint_items))
        || say({ message_code: `hint_${err.code}`, params: body, message: err.hint || "" });
      const na = body.next_action;
      if (err.status === 409 && na && na.message) hint = [hint, `${t("common.next")}${I18n.colon()}${say(na, "na")}`].filter(Boolean).join(" · ");
    }
    box.dataset.code = err.code;
  } else {
    message = String(err && err.message ? err.message : err);
    box.dataset.code = "client";
    console.error(err);
  }
  $("#error-message").textContent = message;
  $("#error-hint").textContent = hint ? `${t("common.hint")}${I18n.colon()}${hint}` : "";
  box.hidden = false;
}
function clearError() { $("#error-box").hidden = true; $("#error-box").dataset.code = ""; }

/** Run an API action with the buttons disabled; errors go to the error box. */
async function run(fn, button) {
  if (S.busy) return null;
  S.busy = true;
  document.body.classList.add("busy");
  const label = button ? button.innerHTML : null;
  if (button) { button.classList.add("working"); button.innerHTML = `<span class="spinner"></span>${label}`; }
  try {
    const r = await fn();
    clearError();
    return r;
  } catch (e) {
    showError(e);
    return null;
  } finally {
    S.busy = false;
    document.body.classList.remove("busy");
    if (button && button.isConnected) { button.classList.remove("working"); button.innerHTML = label; }
  }
}

// ------------------------------------------------------------------ loading

async function loadSession(id, { keepStep = true } = {}) {
  const s = await Api.get(`/sessions/${id}`);
  setSession(s, { keepStep });
  return s;
}

function setSession(s, { keepStep = true } = {}) {
  const changed = !S.session || !s || S.session.id !== s.id;
  S.session = s;
  S.sessionId = s ? s.id : null;
  if (s) localStorage.setItem("gantrycal.session", s.id); else localStorage.removeItem("gantrycal.session");
  if (changed || !keepStep) { S.step = null; S.corner = null; S.station = null; S.vstation = null; S.lastReply = null; }
  if (changed && s) focusViewer(s.id);
  render();
  if (s) refreshPlan().then(() => { if (S.session && S.session.id === s.id) render(); });
  else S.plan = null;
}

/** The session's plan and the next station (GET /next_move; asking arms capture on arrival). */
async function refreshPlan() {
  const s = S.session;
  if (!allows(s, "station", "stations_done")) { S.plan = null; return; }
  // once solved, the plan is only shown: asking without arming, so no push captures by itself
  const arm = !(s.result && !s.result_stale);
  try { S.plan = await Api.get(`/sessions/${s.id}/next_move${arm ? "" : "?arm=false"}`); } catch (e) { S.plan = { error: e }; return; }
  // the plan saw a capture the session view has not: catch up (events can overtake each other)
  const have = freshStations(S.session.stations).length;
  if (S.plan.captured != null && S.plan.captured > have) setTimeout(() => loadSession(s.id).catch(() => {}), 200);
}

function focusViewer(id) {
  // only the picture changes; a viewer that is off (503) is not an error for the operator
  const headers = { "Content-Type": "application/json" };
  if (Api.token()) headers.Authorization = `Bearer ${Api.token()}`;
  fetch("/viser/focus", { method: "PUT", headers, body: JSON.stringify({ session_id: id, lang: I18n.lang }) }).catch(() => {});
}

async function refreshLive() {
  if (!S.health) return;
  const robot = (S.session && S.session.setup && S.session.setup.robot_id) || "default";
  // before the gateway's first push the server answers tcp: null (not an error)
  try { const r = await Api.get(`/robot/tcp?robot_id=${encodeURIComponent(robot)}`); S.robotTcp = r && r.tcp ? r : null; } catch (e) { S.robotTcp = null; }
  if (isSim()) { try { S.sim = await Api.get("/sim"); } catch (e) { /* shown when used */ } }
  updateLiveTcp();
}

function updateLiveTcp() {
  $$(".live-tcp-value").forEach((el) => {
    el.textContent = S.robotTcp ? vec(S.robotTcp.tcp, 2) : t("touch.no_tcp");
    // a TCP restored after a server restart: refused by from_robot until the gateway pushes
    if (S.robotTcp && S.robotTcp.stale) el.textContent += ` — ${t("touch.tcp_stale", { s: num(S.robotTcp.age_s, 0) })}`;
    el.classList.toggle("stale", !!(S.robotTcp && S.robotTcp.stale));
  });
  $$(".live-dist").forEach((el) => {
    const target = JSON.parse(el.dataset.target);
    el.textContent = S.robotTcp ? `${num(Math.hypot(...target.map((x, i) => x - S.robotTcp.tcp[i])), 1)} mm` : "—";
  });
}

// the live stream: every change of any session, robot TCP pushes, sim moves
function connectEvents() {
  if (S.es) S.es.close();
  const es = new EventSource(`${Api.base}/events`);
  S.es = es;
  let wasDown = false;
  es.onopen = () => {
    setLive("on");
    if (wasDown && S.sessionId) loadSession(S.sessionId).catch(() => {});
    if (wasDown) refreshLive();
    wasDown = false;
  };
  es.onerror = () => { setLive("down"); wasDown = true; };
  const onSession = (e) => {
    const ev = JSON.parse(e.data);
    if (S.view === "sessions") renderSessions();
    if (!S.sessionId || ev.session_id !== S.sessionId) return;
    if (ev.what === "deleted") { setSession(null); showView("sessions"); return; }
    if (S.session && ev.revision != null && ev.revision <= S.session.revision) return;
    loadSession(S.sessionId).catch(() => {});
  };
  es.addEventListener("session", onSession);
  es.addEventListener("calibration", (e) => { onSession(e); if (S.view === "history") History.render(); });
  es.addEventListener("robot_tcp", (e) => { const ev = JSON.parse(e.data); S.robotTcp = ev; updateLiveTcp(); previewMoved(); });
  es.addEventListener("sim", () => { previewMoved(); refreshLive(); });
  // the PLC path: a station captured on arrival (or refused) while the operator watches
  es.addEventListener("plc", (e) => {
    const ev = JSON.parse(e.data);
    if (!S.sessionId || ev.session_id !== S.sessionId) return;
    if (ev.what === "capturing" && S.plan) { S.plan.status = "capturing"; render(); }
    if (ev.what === "captured") {
      S.lastCaptured.calibration = ev.station;
      S.failed.calibration = null;
      if (S.station === ev.station) S.station = null; // the next station opens
      S.step = null;
      loadSession(S.sessionId).catch(() => {});
    }
    if (ev.what === "capture_failed") {
      showError(new Api.ApiError(ev.error && ev.error.code === "grid_not_found" ? 422 : 409, ev.error || {}));
      refreshPlan().then(render);
    }
  });
}

function setLive(state) {
  S.live = state;
  $("#live").dataset.state = state;
  $("#live-text").textContent = t(`live.${state}`);
}

// ------------------------------------------------------------------ rendering

function render() {
  I18n.apply();
  $("#lang-toggle").textContent = I18n.lang === "en" ? "中文" : "English";
  $("#sim-badge").hidden = !isSim();
  setLive(S.live);
  const s = S.session;
  $("#session-tag").textContent = s ? `${t("session.label")} ${s.id} · ${s.setup.robot_id}/${s.setup.camera_id}` : "";
  ["wizard", "sessions", "history", "offline"].forEach((v) => {
    $(`#view-${v}`).hidden = S.view !== v;
    $(`#nav-${v}`).classList.toggle("active", S.view === v);
  });
  if (S.view === "wizard") renderWizard();
}

function renderWizard() {
  const s = S.session;
  const shown = shownStep();
  $("#stepper").innerHTML = wizardSteps(s).map((st, i) => {
    const status = stepStatus(st, s);
    const reason = stepReason(st, s);
    const icon = { done: "✓", current: "▶", stale: "!", warn: "!", blocked: "○", failed: "✗", todo: String(i + 1) }[status];
    return `<li><button class="step ${status}${st === shown ? " shown" : ""}" data-action="goto" data-step="${st}"
      data-status="${status}" ${reason ? `data-reason="${h(reason)}" title="${h(t(`reason.${reason}`))}"` : ""} ${status === "blocked" ? "disabled" : ""} aria-current="${st === shown}">
      <span class="step-icon">${icon}</span><span class="step-text"><span class="step-title">${h(t(`step.${st}`))}</span>
      <span class="step-status">${h(t(`status.${status}`))}</span></span></button></li>`;
  }).join("");
  $("#instruction").innerHTML = `<span class="instr-label">${h(t("common.next"))}</span><span id="instruction-text">${h(instructionText(s))}</span>${actionBarHtml(s, shown)}`;
  Mistake.render(s); // gross mistake named by the server, with its one-click fix (mistake.js)
  const stale = (s && s.stale) || [];
  const staleHtml = stale.length ? `<div class="note stale-note">${stale.map((x) => h(t(`stale.${x.what}`, { reason: x.reason_item ? say(x.reason_item) : x.reason }))).join("<br>")}</div>` : "";
  const panel = $("#panel");
  const renderers = { setup: renderSetup, touch: () => renderTouch("calibration"), capture: () => renderCapture("calibration"),
    solve: renderSolve, vtouch: () => renderTouch("verification"), vcapture: () => renderCapture("verification"),
    verify: renderVerify, accept: renderAccept };
  const sameStep = panel.dataset.step === shown && panel.dataset.session === String(s ? s.id : "");
  const scroller = scrollBox();
  const scroll = scroller.scrollTop;
  panel.innerHTML = staleHtml + renderers[shown]();
  panel.dataset.step = shown;
  panel.dataset.session = String(s ? s.id : "");
  scroller.scrollTop = sameStep ? scroll : 0; // each step opens at its top
  restoreInputs(panel);
  updateBoardLinks();
  I18n.apply(panel);
  updateLiveTcp();
  schedulePreview();
}

/** What scrolls the wizard's step: the panel, or the whole work area on a narrow screen. */
function scrollBox() {
  const work = $(".work");
  return work && getComputedStyle(work).overflowY === "auto" ? work : $("#panel");
}

/** The board a new session takes: the simulated rig's, else the server's default (GET /options). */
const defaultBoard = () => (S.sim && S.sim.board) || (S.options && S.options.board) || {};

/** The set-up step's "printable board" links follow the board typed in (GET /board). */
function updateBoardLinks() {
  const links = $$("[data-board-dl]");
  if (!links.length) return;
  const v = (id, d) => { const el = $(`#${id}`); return el && el.value !== "" ? el.value : d; };
  const board = defaultBoard();
  const q = { paper: v("board_paper", "A4"), cols: v("board_cols", board.cols), rows: v("board_rows", board.rows),
    spacing_mm: v("board_spacing", board.spacing_mm), diameter_mm: v("board_diameter", board.diameter_mm), polarity: board.polarity };
  links.forEach((a) => {
    const params = new URLSearchParams({ format: a.dataset.boardDl, ...q });
    a.href = `/api/v1/board?${params}`;
    a.setAttribute("download", `board-${q.cols}x${q.rows}-${q.spacing_mm}mm-${q.paper}.${a.dataset.boardDl}`);
  });
}

function restoreInputs(root) {
  $$("input[data-keep], select[data-keep]", root).forEach((el) => {
    const v = S.inputs[el.dataset.keep];
    if (v === undefined) return;
    if (el.type === "radio") el.checked = el.value === v; else el.value = v;
  });
}

function field(id, labelKey, value, { type = "text", step = null, keep = id, inputmode = null, required = false } = {}) {
  return `<label class="field"><span>${h(t(labelKey))}${required ? ` <b class="req">*</b>` : ""}</span><input class="input" id="${id}" data-keep="${keep}" type="${type}" ${step ? `step="${step}"` : ""} ${inputmode ? `inputmode="${inputmode}"` : ""} ${required ? "required" : ""} value="${h(value ?? "")}"></label>`;
}

/** The server's choice set ``name`` (method, lift, plan: GET /options, the core Literals with
 * the default first and catalog display names), or null before it is loaded. */
const choiceSet = (name) => (S.options && S.options.choices[name]) || null;

/** A choice's display name in the current language (its catalog code), else the value. */
function choiceLabel(name, value) {
  const c = ((choiceSet(name) || {}).choices || []).find((x) => x.value === value);
  return c ? t(`msg.${c.label_code}`) : (value || "—");
}

/** One radio button per choice the server offers for ``name``; ``selected`` or the default checked. */
function radios(name, selected) {
  const set = choiceSet(name);
  if (!set) return "";
  const sel = selected || set.default;
  return `<div class="radios" role="radiogroup" data-choices="${name}">${set.choices.map((c) => `<label class="radio"><input type="radio" name="${name}" value="${h(c.value)}" data-keep="${name}" ${c.value === sel ? "checked" : ""}><span>${h(t(`msg.${c.label_code}`))}</span></label>`).join("")}</div>`;
}

/** An on/off solve option's display name and default (GET /options flags). */
const solveFlag = (name) => ((S.options && S.options.flags) || []).find((f) => f.name === name) || { default: false, label_code: null };

// --- set up
function renderSetup() {
  const s = S.session;
  const board = defaultBoard();
  const summary = s ? `<div class="card"><h3>${h(t("setup.current"))}</h3><dl class="kv">
      <dt>${h(t("setup.robot_id"))}</dt><dd>${h(s.setup.robot_id)}</dd><dt>${h(t("setup.camera_id"))}</dt><dd>${h(s.setup.camera_id)}</dd>
      <dt>${h(t("setup.operator"))}</dt><dd>${h(s.setup.operator || "—")}</dd><dt>${h(t("setup.tolerance"))}</dt><dd>${num(s.setup.tolerance_mm, 3)} mm</dd>
      <dt>${h(t("setup.board"))}</dt><dd>${s.setup.board.cols}×${s.setup.board.rows}, ${num(s.setup.board.spacing_mm, 1)} / ⌀${num(s.setup.board.diameter_mm, 1)} mm</dd>
      <dt>${h(t("solve.method"))}</dt><dd>${h(choiceLabel("method", s.setup.method))}</dd><dt>${h(t("solve.lift"))}</dt><dd>${h(choiceLabel("lift", s.setup.lift))}</dd>
      <dt>${h(t("setup.plan"))}</dt><dd>${h(choiceLabel("plan", s.setup.plan || (choiceSet("plan") || {}).default))}</dd></dl></div>
      <h3>${h(t("setup.new_title"))}</h3>` : "";
  return `<h2>${h(t("step.setup"))}</h2>${summary}<div class="form-grid">
    ${field("robot_id", "setup.robot_id", "gantry-1")}
    ${field("camera_id", "setup.camera_id", "cam-1")}
    ${field("operator", "setup.operator", "", { required: true })}
    ${field("tolerance_mm", "setup.tolerance", S.health && S.health.defaults ? S.health.defaults.tolerance_mm : "", { type: "text", inputmode: "decimal" })}
    </div>
    <div class="form-row"><span class="form-label">${h(t("setup.plan"))}</span>${radios("plan")}</div>
    <details class="card" data-open-key="noise" ${S.open.noise ? "open" : ""}><summary>${h(t("setup.noise"))}</summary><div class="form-grid">
      ${field("robot_repeatability_mm", "setup.robot_repeatability", "", { inputmode: "decimal" })}${field("touch_sigma_mm", "setup.touch_sigma", "", { inputmode: "decimal" })}
    </div><p class="muted small">${h(t("setup.noise_note"))}</p></details>
    <div class="form-row"><span class="form-label">${h(t("solve.method"))}</span>${radios("method")}</div>
    <div class="form-row"><span class="form-label">${h(t("solve.lift"))}</span>${radios("lift")}</div>
    <details class="card"><summary>${h(t("setup.board"))}: ${board.cols}×${board.rows}, ${num(board.spacing_mm, 1)} mm</summary><div class="form-grid">
      ${field("board_cols", "setup.cols", board.cols, { type: "number" })}${field("board_rows", "setup.rows", board.rows, { type: "number" })}
      ${field("board_spacing", "setup.spacing", board.spacing_mm, { type: "number", step: "0.1" })}${field("board_diameter", "setup.diameter", board.diameter_mm, { type: "number", step: "0.1" })}
    </div></details>
    <div class="form-row board-print"><span class="form-label">${h(t("setup.paper"))}</span>
      <select class="input" id="board_paper" data-keep="board_paper"><option value="A4">A4</option><option value="A3">A3</option></select>
      <a class="btn" data-board-dl="pdf" data-testid="board-pdf" download href="#">${h(t("setup.board_pdf"))}</a>
      <a class="btn" data-board-dl="svg" data-testid="board-svg" download href="#">${h(t("setup.board_svg"))}</a></div>
    <p class="muted">${h(t("setup.board_print_note"))}</p>
    <div class="actions"><button class="btn primary big" data-action="create">${h(t("setup.start"))}</button></div>`;
}

// --- touches
function touchSet(phase) { const s = S.session; return phase === "calibration" ? s.touches : verif(s).touches || {}; }
function touchChecks(phase) { const s = S.session; return (phase === "calibration" ? s.touch_checks : verif(s).touch_checks) || []; }

function renderTouch(phase) {
  const s = S.session;
  const touches = touchSet(phase);
  const checks = touchChecks(phase);
  const fresh = freshCorners(touches);
  const flagged = checks.filter((c) => !c.ok).map((c) => c.corner);
  // the selected corner, else the next untouched one, else a flagged one; none when all are good
  const corner = S.corner && corners().includes(S.corner) ? S.corner : (corners().find((c) => !fresh.includes(c)) || flagged[0] || null);
  const provisional = fresh.length < 4;
  const marks = {};
  for (const c of corners()) {
    marks[c] = flagged.includes(c) ? "warn" : fresh.includes(c) ? "ok" : (touches[c] && touches[c].stale ? "stale" : "todo");
  }
  const prefix = phase === "calibration" ? "" : "v";
  const title = phase === "calibration" ? t("step.touch") : t("step.vtouch");
  const intro = phase === "verification" ? `<p class="note">${h(t("vtouch.intro"))}</p>` : "";
  const t0 = corner ? touches[corner] : null;
  const cornerBtns = corners().map((c) => `<button class="btn corner-btn ${marks[c]}${c === corner ? " selected" : ""}" data-action="corner" data-corner="${c}">
      <span class="corner-letter">${c}</span><span class="corner-state">${h(t(`mark.${marks[c]}`))}</span></button>`).join("");
  const live = `<div class="live-tcp"><span>${h(t("touch.live_tcp"))}</span> <b class="live-tcp-value"></b> <small>mm</small></div>`;
  const simBtn = isSim() && corner ? `<button class="btn sim" data-action="touch-sim" data-phase="${phase}" data-corner="${corner}">${h(t("sim.touch", { corner }))}</button>` : "";
  const typed = !corner ? "" : `<div class="typed"><span class="form-label">${h(t("touch.typed"))}</span>
      ${["x", "y", "z"].map((a) => `<input class="input num" type="text" inputmode="decimal" data-keep="${prefix}touch_${a}" id="${prefix}touch_${a}" placeholder="${a} mm">`).join("")}
      <button class="btn" data-action="touch-typed" data-phase="${phase}" data-corner="${corner}">${h(t("touch.record_typed"))}</button></div>`;
  const rec = t0 ? `<div class="touch-rec ${marks[corner]}">${h(t("touch.recorded", { corner, base: vec(t0.base, 3), source: t(`source.${t0.source}`) }))}
      ${(t0.warning_items || t0.warnings || []).map((w) => `<div class="touch-warning">⚠ ${h(say(w))}</div>`).join("")}</div>` : "";
  const rows = checks.map((c) => `<tr class="${c.ok ? (provisional ? "prov" : "ok") : "warn"}"><td class="big-cell">${h(c.corner)}</td><td>${num(c.deviation_mm, 3)} mm</td>
      <td>${c.ok ? (provisional ? "≈" : "✓") : "⚠"} ${h(c.ok && provisional ? t("touch.provisional", { text: say(c) }) : say(c))}</td><td>${c.ok ? "" : `<button class="btn warn-btn" data-action="retouch" data-phase="${phase}" data-corner="${h(c.corner)}">${h(t("touch.again"))}</button>`}</td></tr>`).join("");
  const tol = s.touch_tolerance_mm != null ? num(s.touch_tolerance_mm, 2) : "—";
  const verdict = fresh.length === 4
    ? `<div class="verdict ${flagged.length ? "fail" : "pass"}" data-testid="touch-verdict"><span class="verdict-word">${flagged.length ? "⚠" : "✓"}</span><span>${h(flagged.length ? t("touch.v_bad", { corners: flagged.join(", "), tol }) : t("touch.v_good", { tol }))}</span></div>` : "";
  const checksHtml = `<h3>${h(t("touch.check_title"))}</h3><p class="muted small" data-testid="touch-threshold">${h(t("touch.threshold", { tol }))}</p>` + (checks.length
    ? `<table class="table checks"><thead><tr><th>${h(t("touch.corner"))}</th><th>${h(t("touch.deviation"))}</th><th>${h(t("touch.result"))}</th><th></th></tr></thead><tbody>${rows}</tbody></table>`
    : `<p class="muted">${h(t("touch.check_pending"))}</p>`);
  const target = corner ? `<h3 class="touch-target">${h(t("touch.touch_corner", { corner }))}</h3>
        ${live}
        <div class="actions">${simBtn}<button class="btn" data-action="touch-robot" data-phase="${phase}" data-corner="${corner}">${h(t("touch.use_robot"))}</button></div>
        ${typed}` : `<p class="ok-text">✓ ${h(t("touch.all_recorded"))}</p>`;
  return `<h2>${h(title)}</h2>${verdict}${intro}<div class="touch-layout">
      <div class="board-box">${Board.svg(s.board_geometry, { highlight: corner, marks, title: t("touch.board_alt") })}
        ${corner ? `<div class="board-caption">${h(t("touch.board_caption", { corner }))}</div>` : ""}</div>
      <div class="touch-side"><div class="corner-btns">${cornerBtns}</div>
        ${target}${rec}
      </div></div>${checksHtml}`;
}

// --- stations
function stationList(phase) { const s = S.session; return phase === "calibration" ? s.stations || [] : verif(s).stations || []; }

function stationNames(phase) {
  const have = stationList(phase).map((x) => x.name);
  const base = phase === "calibration" ? requiredStations() : verifyStations();
  const extra = have.filter((n) => !base.includes(n));
  return [...base, ...extra];
}

function nextExtraName(phase) {
  const have = stationList(phase).map((x) => x.name);
  const [prefix, start] = phase === "calibration" ? ["S", 3] : ["V", 5];
  let i = start;
  while (have.includes(`${prefix}${i}`)) i++;
  return `${prefix}${i}`;
}

function simTarget(phase, name) {
  const sim = S.sim;
  if (!sim) return null;
  const add = (a, b) => a.map((x, i) => x + b[i]);
  if (phase === "calibration") {
    const p0 = stationByName(freshStations(stationList("calibration")), "P0");
    const ref = p0 ? p0.tcp : sim.p0_tcp;
    if (name === "P0") return sim.suggested_tcp; // where the board is (also after it moved)
    const offsets = sim.station_offsets_mm || {}; // calib_core.simulate: from P0
    const d = offsets[name] || offsets.extra;
    return d ? add(ref, d) : null;
  }
  const vt = sim.verification_tcps || {}; // calib_core.simulate, around the moved board
  return vt[name] || Object.values(vt)[0] || null;
}

function stationInstruction(phase, name) {
  if (phase === "verification") return t("capture.instr_verify", { station: name });
  if (name === "P0") return t("capture.instr_p0");
  if (name === "PX" || name === "PY") return t("capture.instr_axis", { station: name, axis: name[1], mm: suggestedMoveMm() });
  return t("capture.instr_extra", { station: name });
}

function planStations() { return (S.plan && S.plan.stations) || []; }

function renderCapture(phase) {
  const s = S.session;
  const list = stationList(phase);
  const fresh = freshStations(list).map((x) => x.name);
  const plan = phase === "calibration" ? planStations() : [];
  const planNames = plan.map((x) => x.name);
  const base = phase === "calibration" ? (planNames.length ? planNames : requiredStations()) : verifyStations();
  const names = [...base, ...list.map((x) => x.name).filter((n) => !base.includes(n))];
  const key = phase === "calibration" ? "station" : "vstation";
  let name = S[key];
  if (!name || !/^[A-Za-z0-9_-]+$/.test(name)) {
    name = phase === "calibration" && planPending(s) ? S.plan.station : names.find((n) => !fresh.includes(n)) || names[0];
  }
  const st = stationByName(list, name);
  const btns = names.map((n) => {
    const x = stationByName(list, n);
    const inPlan = plan.find((e) => e.name === n);
    const mark = !x ? (inPlan && inPlan.captured ? "ok" : "todo") : x.stale ? "stale" : (x.warnings && x.warnings.length ? "warn" : "ok");
    return `<button class="btn station-btn ${mark}${n === name ? " selected" : ""}" data-action="station" data-key="${key}" data-name="${n}">
      <span class="corner-letter">${h(n)}</span><span class="corner-state">${h(t(`mark.${mark}`))}</span></button>`;
  }).join("") + `<button class="btn station-btn add" data-action="station" data-key="${key}" data-name="${nextExtraName(phase)}">＋ ${h(t("capture.extra"))}</button>`;
  const planEntry = plan.find((x) => x.name === name);
  const target = planEntry && planEntry.tcp ? planEntry.tcp : (name === "P0" && S.plan && S.plan.tcp) || (isSim() ? simTarget(phase, name) : null);
  const title = phase === "calibration"
    ? `${t("step.capture_plan")} · ${t(`plan.kind_${(S.plan && S.plan.plan) || s.setup.plan || (choiceSet("plan") || {}).default}`)}`
    : t("step.vcapture");
  // one count: the shown station's place in the plan ("7/14" = the 7th of 14), as the
  // instruction says it; the station buttons below show which are captured
  const total = phase === "calibration" ? plan.length || names.length : verifyStations().length;
  const idx = names.indexOf(name) + 1;
  const progress = `<span class="progress-pill" data-testid="plan-progress" title="${h(t("capture.captured_n", { n: fresh.length }))}">${idx}/${Math.max(total, idx)}</span>`;
  const head = `<div class="plan-head">${progress}<div class="plan-target"><b>${h(t("capture.station", { station: name }))}</b>
      ${target ? `<span>${h(t("capture.target_tcp"))} <b class="mono" data-testid="target-tcp">${vec(target, 1)}</b> mm</span>` : `<span>${h(stationInstruction(phase, name))}</span>`}
      ${planEntry && planEntry.adds ? `<span class="adds">${h(t("plan.adds"))} ${h(t(`plan.${planEntry.adds}`))}</span>` : ""}</div></div>`;
  const live = `<div class="live-tcp"><span>${h(t("touch.live_tcp"))}</span> <b class="live-tcp-value"></b> <small>mm</small>${target ? ` <span class="muted">${h(t("capture.to_target"))} <b class="live-dist" data-target="${h(JSON.stringify(target))}"></b></span>` : ""}</div>`;
  const p = S.plan;
  const plc = phase === "calibration" && p && !p.error && p.station === name && p.auto_capture
    ? `<p class="note plc-note" data-testid="plc-status">${h(t(`plc.${p.status || "moving"}`, { station: name, tol: p.tolerance_mm, s: p.settle_s }))}</p>` : "";
  const planErr = phase === "calibration" && p && p.error ? `<p class="note fail-note">${h(p.error.message || "")}</p>` : "";
  const canCapture = S.health && S.health.source !== "upload";
  const manual = canCapture ? `<button class="btn" data-action="capture" data-phase="${phase}" data-name="${name}">${h(st ? t("capture.retake", { station: name }) : t("capture.capture_here", { station: name }))}</button>` : "";
  const jog = isSim() && target ? `<button class="btn sim" data-action="sim-move" data-testid="sim-to-target" data-tcp="${h(JSON.stringify(target))}">${h(t("sim.move", { tcp: vec(target, 1) }))}</button>` : "";
  const up = S.upload;
  const upload = `<details class="card upload" data-open-key="upload" ${!canCapture || S.open.upload || up.image || up.cloud ? "open" : ""}><summary>${h(t("capture.upload_title"))}</summary>
      <label class="dropzone" id="station-drop" data-phase="${phase}" data-name="${name}">
        <input type="file" id="station-files" multiple hidden>
        <span>${h(t("capture.drop"))}</span>
        <span class="drop-files">${h(t("capture.image"))}: <b>${h(up.image ? up.image.name : "—")}</b> · ${h(t("capture.cloud"))}: <b>${h(up.cloud ? up.cloud.name : "—")}</b></span>
      </label>
      <div class="typed"><span class="form-label">${h(t("capture.tcp"))}</span>
        ${["x", "y", "z"].map((a) => `<input class="input num" type="text" inputmode="decimal" data-keep="up_tcp_${a}" id="up_tcp_${a}" placeholder="${a} mm">`).join("")}
        <button class="btn" data-action="fill-tcp">${h(t("capture.use_live_tcp"))}</button></div>
      <div class="progress" id="station-progress" hidden><div class="bar"></div><span class="progress-text"></span></div>
      <div class="actions"><button class="btn primary" data-action="upload-station" data-phase="${phase}" data-name="${name}" ${up.image && up.cloud ? "" : "disabled"}>${h(t("capture.upload", { station: name }))}</button></div>
    </details>`;
  // what the camera saw: a refused capture first of all, else the selected or the last station
  const failed = S.failed[phase];
  const shownSt = st || stationByName(list, S.lastCaptured[phase]);
  let result = "";
  const failedHtml = failed ? failedResult(s, failed) : ""; // above the live view: first of all
  if (shownSt) result += (shownSt !== st ? `<h3 class="last-title">${h(t("capture.last", { station: shownSt.name }))}</h3>` : "") + stationResult(s, shownSt, phase);
  if (!result && !failed) result = `<p class="muted">${h(t("capture.none_yet", { station: name }))}</p>`;
  let cont = "";
  if (phase === "calibration" && requiredStations().every((n) => fresh.includes(n)) && planPending(s)) {
    cont = `<button class="btn" data-action="goto" data-step="solve">${h(t("capture.solve_now", { n: fresh.length }))}</button>`;
  }
  if (phase === "verification" && fresh.length > 0) cont = `<button class="btn" data-action="goto" data-step="verify">${h(t("vcapture.to_verify", { n: fresh.length }))} →</button>`;
  // a corner flagged after stations were captured: the touch step asks for it again; say it here
  const bad = phase === "calibration" ? flaggedCorners("calibration") : [];
  const badNote = bad.length ? `<div class="note fail-note" data-testid="capture-bad-corner">${h(t("na.retouch", { corner: bad[0] }))} ${actionButton(`retouch:${bad[0]}`)}</div>` : "";
  return `<h2>${h(title)}</h2>${head}${badNote}${plc}${planErr}
    <div class="actions">${manual}${cont}</div>${live}${failedHtml}${previewHtml()}
    ${result}<div class="station-btns">${btns}</div>${isSim() ? simControls(jog) : ""}${upload}`;
}

// ------------------------------------------------------------------ live preview
// GET /camera/preview.jpg while a capture step is on screen, one request at a time. A TCP push
// or a simulator move (the event stream) sends the next request at once — the server holds it
// until its paced renderer may draw the new TCP (backend/preview.py) — so the view follows a
// moving gantry within ~0.5 s; standing still, a poll every PREVIEW_MS with If-None-Match
// costs a 304.
const PREVIEW_MS = 1000;
const PREVIEW_MIN_GAP_MS = 50; // between two requests, whatever wakes the loop
S.preview = { url: null, etag: null, found: null, expected: null, tcp: null, loop: false, inflight: false, moved: false, timer: null, idleMs: PREVIEW_MS };

/** The gantry moved (a robot_tcp or sim event): fetch the view now if the loop is waiting. */
function previewMoved() {
  const p = S.preview;
  p.moved = true;
  if (p.loop && !p.inflight && p.timer) { clearTimeout(p.timer); p.timer = setTimeout(tickPreview, PREVIEW_MIN_GAP_MS); }
}

function previewHtml() {
  if (!S.health) return "";
  if (!S.health.preview) return `<p class="muted small" data-testid="no-preview">${h(t("preview.none"))}</p>`;
  return `<div class="preview-card" data-testid="live-preview"><div class="shot" style="aspect-ratio:${(S.sim && S.sim.image_size || [4, 3]).join("/")}">
      <img id="preview-img" alt="${h(t("preview.title"))}" ${S.preview.url ? `src="${S.preview.url}"` : ""}></div>
    <div><h3>${h(t("preview.title"))}</h3><p id="preview-text" class="small">${h(previewText())}</p></div></div>`;
}

function previewText() {
  const p = S.preview;
  if (p.found == null) return t("preview.waiting");
  const tcp = vec(p.tcp, 1);
  return p.found > 0 ? t("preview.found", { found: p.found, expected: p.expected, tcp }) : t("preview.not_found", { tcp });
}

function previewWanted() {
  return S.view === "wizard" && !!S.health && !!S.health.preview && !!S.session
    && ["capture", "vcapture"].includes(shownStep()) && document.visibilityState === "visible";
}

/** One polling loop at most: started by a render that shows a capture step, it ends by itself
 * when none is shown. */
function schedulePreview() {
  if (!S.preview.loop && previewWanted()) { S.preview.loop = true; tickPreview(); }
}

async function tickPreview() {
  const p = S.preview;
  p.timer = null;
  if (!previewWanted()) { p.loop = false; return; }
  p.inflight = true;
  p.moved = false; // a move reported from now on asks for one more frame
  try {
    const r = await fetch(`${Api.base}/camera/preview.jpg`, { cache: "no-store", headers: p.etag ? { "If-None-Match": p.etag } : {} });
    if (r.status === 200) {
      const url = URL.createObjectURL(await r.blob());
      if (p.url) URL.revokeObjectURL(p.url);
      p.url = url;
      p.etag = r.headers.get("ETag");
    }
    if (r.status === 200 || r.status === 304) {
      p.found = Number(r.headers.get("X-Circles-Found"));
      p.expected = Number(r.headers.get("X-Circles-Expected"));
      p.tcp = (r.headers.get("X-Preview-Tcp") || "").split(",").map(Number);
    }
    const img = $("#preview-img");
    if (img && p.url && img.getAttribute("src") !== p.url) img.src = p.url;
    const txt = $("#preview-text");
    if (txt) txt.textContent = previewText();
  } catch (e) { /* the live dot shows a lost server; the preview just pauses */ }
  p.inflight = false;
  p.timer = setTimeout(tickPreview, p.moved ? PREVIEW_MIN_GAP_MS : p.idleMs);
}

/** The simulator's own controls: jog the gantry, put the rig back. */
function simControls(toTarget = "") {
  const steps = [1, 10, 50];
  const jb = (axis, sign) => `<button class="btn jog" data-action="jog" data-axis="${axis}" data-sign="${sign}">${sign > 0 ? "+" : "−"}${"XYZ"[axis]}</button>`;
  return `<details class="card sim-card" data-open-key="sim" ${S.open.sim ? "open" : ""}><summary>${h(t("sim.controls"))}</summary>
    ${toTarget ? `<div class="actions">${toTarget}</div>` : ""}<div class="jog-grid">${[0, 1, 2].map((a) => jb(a, -1) + jb(a, 1)).join("")}</div>
    <div class="row"><span class="form-label">${h(t("sim.jog_step"))}</span>${steps.map((x) => `<button class="btn${S.jogStep === x ? " primary" : ""}" data-action="jog-step" data-step-mm="${x}">${x} mm</button>`).join("")}
      <button class="btn" data-action="sim-centre">${h(t("sim.to_board"))}</button>
      <button class="btn danger" data-action="sim-reset">${h(t("sim.reset"))}</button></div></details>`;
}

/** A refused capture: its image (as the camera saw it) and why it was refused. */
function failedResult(s, f) {
  const b = f.body || {};
  const det = b.detection || {};
  const [w, hgt] = b.image_size || det.image_size || [4, 3];
  const reason = b.params && b.params.reason ? say(b.params.reason) : (det.reason || b.message || "");
  return `<div class="station-result failed" data-testid="failed-capture">
    <div class="shot" style="aspect-ratio:${w}/${hgt}"><img src="${h(f.url)}" alt="${h(f.name || "")}">${Board.detectionSvg(s.board_geometry, det, w, hgt)}</div>
    <div class="stats"><div class="verdict fail"><span class="verdict-word">✗</span><span>${h(t("capture.refused", { station: f.name || "" }))}</span></div>
      <p>${h(reason)}</p>${det.blob_count != null ? `<p class="muted">${h(t("capture.blobs", { n: det.blob_count }))}</p>` : ""}
      <p class="muted">${h(I18n.sayAll(b.hint_items) || b.hint || "")}</p></div></div>`;
}

function stationResult(s, st, phase) {
  const det = st.detection || {};
  const found = st.circles_found, expected = st.circles_expected;
  const holes = st.holes || [];
  const items = st.warning_items || st.warnings || [];
  const edge = items.some((w) => w && w.code === "board_near_edge");
  const checks = [
    [!edge, t(edge ? "capture.v_edge" : "capture.v_in_view")],
    [found === expected, t("capture.v_circles", { found: found ?? "—", expected: expected ?? "—" })],
    [!holes.length, holes.length ? t("capture.v_holes", { n: holes.length }) : t("capture.v_no_holes")],
  ];
  const good = checks.every((c) => c[0]);
  const warnings = items.filter((w) => !(w && w.code === "board_near_edge")).map((w) => `<li>⚠ ${h(say(w))}</li>`).join("");
  const url = `${st.image_url}?t=${encodeURIComponent(st.recorded_at)}`;
  return `<div class="station-result ${st.stale ? "stale" : ""}" data-testid="station-result" data-station="${h(st.name)}">
    <div class="shot" style="aspect-ratio:${st.width}/${st.height}"><img src="${url}" alt="${h(st.name)}">${Board.detectionSvg(s.board_geometry, det, st.width, st.height, holes)}</div>
    <div class="stats">
      <div class="verdict ${good ? "pass" : "warnv"}" data-testid="capture-verdict"><span class="verdict-word">${good ? "✓" : "⚠"}</span><span>${h(t(good ? "capture.v_good" : "capture.v_check", { station: st.name }))}</span></div>
      <ul class="vchecks">${checks.map(([ok, text]) => `<li class="${ok ? "ok" : "warn"}">${ok ? "✓" : "⚠"} ${h(text)}</li>`).join("")}</ul>
      <div class="stat ${found === expected ? "ok" : "warn"}"><span class="stat-label">${h(t("capture.circles"))}</span><span class="stat-value" data-testid="circles">${found ?? "—"}/${expected ?? "—"}</span></div>
      <div class="stat ${st.valid_fraction >= 0.9 ? "ok" : "warn"}"><span class="stat-label">${h(t("capture.valid"))}</span><span class="stat-value small">${pct(st.valid_fraction)}</span></div>
      <div class="stat"><span class="stat-label">${h(t("capture.tcp_used"))} (${h(t(`source.${st.tcp_source}`))})</span><span class="stat-value small">${vec(st.tcp, 2)}</span></div>
      ${st.stale ? `<div class="stat warn"><span class="stat-value small">${h(t("status.stale"))}</span></div>` : ""}
      ${warnings ? `<ul class="warnings">${warnings}</ul>` : ""}
    </div></div>`;
}

// --- solve
function renderSolve() {
  const s = S.session;
  const r = s.result;
  const method = s.result_info && s.result_info.method || s.setup.method;
  const lift = s.result_info && s.result_info.lift || s.setup.lift;
  const canSolve = allows(s, "solve");
  const opts = (r && r.options) || {};
  const corr = (k) => (S.inputs[k] !== undefined ? S.inputs[k] === "1" : k in opts ? !!opts[k] : solveFlag(k).default);
  const sw = (k) => `<label class="radio switch"><input type="checkbox" id="${k}" data-switch="${k}" ${corr(k) ? "checked" : ""}><span>${h(solveFlag(k).label_code ? t(`msg.${solveFlag(k).label_code}`) : k)}</span></label>`;
  const options = `<div class="form-row"><span class="form-label">${h(t("solve.method"))}</span>${radios("method", method)}</div>
    <div class="form-row"><span class="form-label">${h(t("solve.lift"))}</span>${radios("lift", lift)}</div>
    <div class="form-row"><span class="form-label">${h(t("solve.corrections"))}</span><div class="radios">${sw("correct_sensor_scale")}${sw("correct_axes")}</div></div>
    <p class="muted small">${h(t("solve.corrections_note"))}</p>
    <div class="actions"><button class="btn ${r ? "" : "primary big"}" data-action="solve" ${canSolve ? "" : "disabled"}>${h(r ? t("solve.again") : t("solve.solve"))}</button></div>`;
  const planNote = planPending(s) ? `<p class="note">${h(t("solve.plan_pending", { n: freshStations(s.stations).length, total: S.plan.total }))}</p>` : "";
  if (!r) return `<h2>${h(t("step.solve"))}</h2>${planNote}${options}`;
  const summary = t("solve.summary_used", { method: choiceLabel("method", r.method), lift: choiceLabel("lift", s.result_info && s.result_info.lift), n: (r.stations_used || []).length });
  return `<h2>${h(t("step.solve"))}</h2>${solveVerdict(s)}${actionDiagnostics(r)}<p>${h(summary)}</p>
    ${solveResult(s, r)}<details class="card" data-open-key="solve-options" ${S.open["solve-options"] ? "open" : ""}><summary>${h(t("solve.options"))}</summary>${options}</details>`;
}

/** The solve's verdict: the expected error at the working distance (from the 1σ) against the
 * tolerance, as the server computed it (backend/verdicts.py). */
function solveVerdict(s) {
  const v = s.solve_verdict;
  if (!v || s.result_stale) return "";
  const pass = v.verdict === "pass";
  return `<div class="verdict ${pass ? "pass" : "warnv"}" data-testid="solve-verdict" data-verdict="${h(v.verdict)}"><span class="verdict-word">${h(t(pass ? "verify.pass" : "solve.warn"))}</span>
    <span>${h(t(pass ? "solve.v_pass" : "solve.v_warn", { e: num(v.expected_error_mm, 3), d: num(v.working_distance_mm, 0), k: v.sigmas, ke: num(v.sigmas * v.expected_error_mm, 3), tol: num(v.tolerance_mm, 2) }))}</span></div>`;
}

/** Diagnostics that ask for an action (warnings, errors), above everything else. */
function actionDiagnostics(r) {
  const act = (r.diagnostics || []).filter((d) => d.severity !== "info");
  if (!act.length) return "";
  return `<div class="card act-card" data-testid="action-diagnostics"><ul class="diags">${act.map((d) => `<li class="diag ${d.severity}"><span class="sev">${{ warning: "⚠", error: "✗" }[d.severity] || "•"}</span><span>${h(diagnosticText(d))}</span>${d.action ? actionButton(d.action) : ""}</li>`).join("")}</ul></div>`;
}

function matrixHtml(M) {
  return `<table class="matrix" data-testid="matrix">${M.map((row, i) => `<tr>${row.map((x, j) => `<td>${num(x, j === 3 && i < 3 ? 3 : 6)}</td>`).join("")}</tr>`).join("")}</table>`;
}

function solveResult(s, r) {
  const e = r.euler_deg || {};
  const stale = s.result_stale ? `<div class="note stale-note">${h(t("solve.stale"))}</div>` : "";
  const tol = s.setup.tolerance_mm;
  const outliers = (r.touch_residuals || []).filter((x) => x.weight < 0.5 || x.norm_mm > 0.2);
  const diag = (r.diagnostics || []).filter((d) => d.severity === "info").map((d) => {
    const act = d.action ? actionButton(d.action) : "";
    return `<li class="diag ${d.severity}"><span class="sev">${{ info: "ℹ", warning: "⚠", error: "✗" }[d.severity] || "•"}</span><span>${h(diagnosticText(d))}</span>${act}</li>`;
  }).join("");
  const resid = (r.touch_residuals || []).map((x) => `<tr class="${outliers.includes(x) ? "warn" : ""}"><td>${h(x.label)}</td><td>${vec(x.residual_mm, 3)}</td><td>${num(x.norm_mm, 3)}</td><td>${num(x.weight, 2)}</td>
      <td>${outliers.includes(x) ? actionButton(`retouch:${x.label}`) : ""}</td></tr>`).join("");
  return `${stale}<div class="result-grid">
    <div class="card"><h3>${h(t("solve.matrix"))}</h3>${matrixHtml(r.cam2tool)}<p class="muted">${h(t("solve.matrix_note"))}</p></div>
    <div class="card"><h3>${h(t("solve.rotation"))}</h3><dl class="kv">
      <dt>${h(t("solve.quaternion"))}</dt><dd data-testid="quaternion">${vec(r.quaternion_wxyz, 6)}</dd>
      <dt>${h(t("solve.euler"))}</dt><dd>${vec(e.angles, 4)} °</dd>
      <dt>${h(t("solve.convention"))}</dt><dd class="small">${h(e.convention || "")}</dd>
      <dt>${h(t("solve.translation"))}</dt><dd>${vec(r.T || r.cam2tool.slice(0, 3).map((row) => row[3]), 3)} mm</dd>
      <dt>${h(t("solve.sigma_rot"))}</dt><dd>${vec(r.rotation_sigma_deg, 4)} °</dd>
      <dt>${h(t("solve.sigma_t"))}</dt><dd>${vec(r.translation_sigma_mm, 4)} mm</dd>
      <dt>${h(t("solve.camera_fit"))}</dt><dd>${num(r.camera_rms_mm, 4)} mm</dd>
      <dt>${h(t("solve.used"))}</dt><dd>${h((r.stations_used || []).join(", "))} · ${h(choiceLabel("method", r.method))} · ${h(choiceLabel("lift", r.lift || (r.options && r.options.lift)))}</dd></dl></div></div>
    <div class="card"><h3>${h(t("solve.diagnostics"))}</h3><ul class="diags">${diag || `<li>${h(t("solve.no_diag"))}</li>`}</ul></div>
    <div class="card"><h3>${h(t("solve.residuals"))} ${outliers.length ? `<span class="badge warn">${h(t("solve.outliers", { n: outliers.length }))}</span>` : `<span class="badge ok">${h(t("solve.no_outliers"))}</span>`}</h3>
      <table class="table"><thead><tr><th>${h(t("touch.corner"))}</th><th>${h(t("solve.residual"))} (mm)</th><th>|r| mm</th><th>${h(t("solve.weight"))}</th><th></th></tr></thead><tbody>${resid}</tbody></table></div>
    <p class="muted">${h(t("solve.tolerance_note", { tol }))}</p>`;
}

// a diagnostic is a catalog sentence (message_code + params, calib_core/catalog/); results
// stored before systematics carried display params show their English message
// a noise warning names the setting to correct: the CLI its flag (--touch-sigma), the wizard
// its set-up field (the server's setting_field: the field's name, as in field() below)
const SETTING_FIELD_LABELS = { touch_sigma_mm: "setup.touch_sigma", robot_repeatability_mm: "setup.robot_repeatability" };
function diagnosticText(d) {
  const label = d.setting_field && SETTING_FIELD_LABELS[d.setting_field];
  if (label && d.params) return say({ ...d, params: { ...d.params, flag: t("solve.setting_field", { label: t(label) }) } });
  return say(d);
}

function actionButton(action) {
  const [kind, arg] = String(action).split(":");
  if (kind === "retouch") return `<button class="btn warn-btn" data-action="retouch" data-phase="calibration" data-corner="${h(arg)}">${h(t("touch.again_corner", { corner: arg }))}</button>`;
  if (kind === "recapture") return `<button class="btn warn-btn" data-action="recapture" data-name="${h(arg)}">${h(t("capture.again_station", { station: arg }))}</button>`;
  return "";
}

// --- verify
function renderVerify() {
  const s = S.session;
  const v = verif(s);
  const r = v.result;
  const canVerify = allows(s, "verify_pass", "verify_fail");
  let out = `<h2>${h(t("step.verify"))}</h2><p class="muted">${h(t("verify.intro", { n: freshStations(v.stations).length, tol: s.setup.tolerance_mm }))}</p>
    <div class="actions"><button class="btn primary big" data-action="verify" ${canVerify ? "" : "disabled"}>${h(r ? t("verify.again") : t("verify.verify"))}</button>
    <button class="btn" data-action="goto" data-step="vcapture">${h(t("verify.more_stations"))}</button></div>`;
  if (r) out += verifyResult(s, r, v.result_stale);
  return out;
}

function barChart(points, tol) {
  const W = 640, H = 220, padL = 48, padB = 40, padT = 12;
  const max = Math.max(tol * 1.25, ...points.map((p) => p.norm_mm));
  const bw = (W - padL - 8) / Math.max(points.length, 1);
  const y = (v) => padT + (H - padT - padB) * (1 - v / max);
  const bars = points.map((p, i) => {
    const ok = p.norm_mm <= tol;
    const x = padL + i * bw + bw * 0.15;
    return `<rect x="${x}" y="${y(p.norm_mm)}" width="${bw * 0.7}" height="${y(0) - y(p.norm_mm)}" class="${ok ? "bar-ok" : "bar-bad"}"><title>${h(p.station)} ${h(p.corner)}: ${num(p.norm_mm)} mm</title></rect>`
      + `<text x="${x + bw * 0.35}" y="${H - padB + 14}" text-anchor="middle" class="bar-label">${h(p.corner)}</text>`
      + (i % 4 === 0 ? `<text x="${x + bw * 0.35}" y="${H - padB + 30}" text-anchor="start" class="bar-group">${h(p.station)}</text>` : "");
  }).join("");
  const ticks = [0, max / 2, max].map((v) => `<text x="${padL - 6}" y="${y(v) + 4}" text-anchor="end" class="bar-label">${num(v, 2)}</text><line x1="${padL}" x2="${W - 4}" y1="${y(v)}" y2="${y(v)}" class="grid"/>`).join("");
  return `<svg class="chart" viewBox="0 0 ${W} ${H}" role="img" data-testid="chart">${ticks}${bars}
    <line x1="${padL}" x2="${W - 4}" y1="${y(tol)}" y2="${y(tol)}" class="tol-line"/>
    <text x="${W - 6}" y="${y(tol) - 5}" text-anchor="end" class="tol-text">${h(t("verify.tolerance"))} ${num(tol, 3)} mm</text>
    <text x="12" y="${padT + 4}" class="bar-label" transform="rotate(-90 12 ${padT + 4})" text-anchor="end">|e| mm</text></svg>`;
}

function verifyResult(s, r, stale) {
  const tol = r.tolerance_mm;
  const rows = r.points.map((p) => `<tr class="${p.norm_mm <= tol ? "ok" : "bad"}"><td>${h(p.station)}</td><td>${h(p.corner)}</td><td>${vec(p.error_mm, 3)}</td><td><b>${num(p.norm_mm, 3)}</b></td><td>${p.norm_mm <= tol ? "✓" : "✗"}</td></tr>`).join("");
  return `${stale ? `<div class="note stale-note">${h(t("verify.stale"))}</div>` : ""}
    <div class="verdict ${r.passed ? "pass" : "fail"}" data-testid="verdict"><span class="verdict-word">${h(r.passed ? t("verify.pass") : t("verify.fail"))}</span>
      <span>${h(t("verify.summary", { mean: num(r.mean_mm), max: num(r.max_mm), rms: num(r.rms_mm), tol: num(tol, 3), n: r.points.length }))}</span></div>
    <div class="card">${barChart(r.points, tol)}</div>
    <div class="card scroll"><table class="table"><thead><tr><th>${h(t("verify.station"))}</th><th>${h(t("touch.corner"))}</th><th>${h(t("verify.error"))} (x, y, z) mm</th><th>|e| mm</th><th></th></tr></thead><tbody>${rows}</tbody></table></div>
    ${r.passed && allows(s, "accept") ? `<div class="actions"><button class="btn primary big" data-action="goto" data-step="accept">${h(t("verify.to_accept"))} →</button></div>` : ""}
    ${!r.passed ? `<div class="note fail-note">${h(t("verify.fail_help"))}<div class="actions"><button class="btn warn-btn" data-action="goto" data-step="vtouch">${h(t("verify.retouch"))}</button><button class="btn warn-btn" data-action="goto" data-step="touch">${h(t("verify.redo_calibration"))}</button></div></div>` : ""}`;
}

// --- accept
function renderAccept() {
  const s = S.session;
  const v = verif(s).result || {};
  const cal = S.calibration;
  const accepted = s.state === "accepted";
  const downloads = `<div class="card"><h3>${h(t("accept.downloads"))}</h3><div class="actions">
      <a class="btn" href="${Api.base}/sessions/${s.id}/bundle" download data-testid="bundle-link">⇩ ${h(t("accept.bundle"))}</a>
      ${s.calibration_id != null ? `<a class="btn" href="${Api.base}/calibrations/${s.calibration_id}" download="calibration-${s.calibration_id}.json">⇩ ${h(t("accept.json"))}</a>` : ""}
      ${s.result ? ((S.options && S.options.export_formats) || []).map((f) => `<a class="btn" href="${Api.base}/sessions/${s.id}/export?format=${f}&lang=${encodeURIComponent(I18n.lang)}" download data-testid="export-${f}">⇩ ${h(t(`export.${f}`))}</a>`).join("")
        + `<a class="btn" href="${Api.base}/sessions/${s.id}/report?lang=${encodeURIComponent(I18n.lang)}" target="_blank" data-testid="report-link">${h(t("accept.report"))}</a>` : ""}
    </div></div>`;
  if (accepted) {
    return `<h2>${h(t("step.accept"))}</h2><div class="verdict pass" data-testid="accepted"><span class="verdict-word">${h(t("accept.done"))}</span>
      <span>${h(t("accept.done_text", { id: s.calibration_id, robot: s.setup.robot_id, camera: s.setup.camera_id }))}</span></div>
      ${cal ? `<dl class="kv card"><dt>${h(t("accept.name"))}</dt><dd>${h(cal.name || "—")}</dd><dt>${h(t("accept.by"))}</dt><dd>${h(cal.accepted_by || "—")}</dd>
        <dt>${h(t("accept.when"))}</dt><dd>${h(new Date(cal.accepted_at * 1000).toLocaleString(I18n.lang))}</dd><dt>${h(t("solve.method"))}</dt><dd>${h(choiceLabel("method", cal.method))} / ${h(choiceLabel("lift", cal.lift))}</dd>
        <dt>${h(t("accept.figures"))}</dt><dd>${h(t("verify.summary_short", { mean: num(cal.verification && cal.verification.mean_mm), max: num(cal.verification && cal.verification.max_mm) }))}</dd></dl>` : ""}
      ${downloads}<div class="actions"><button class="btn big" data-action="new-session">${h(t("sessions.new"))}</button></div>`;
  }
  return `<h2>${h(t("step.accept"))}</h2><p>${h(t("accept.intro", { mean: num(v.mean_mm), max: num(v.max_mm) }))}</p>
    <div class="form-grid">${field("cal_name", "accept.name", "")}${field("accepted_by", "accept.by", s.setup.operator || "", { required: true })}</div>
    <div class="actions"><button class="btn primary big" data-action="accept" ${allows(s, "accept") ? "" : "disabled"}>${h(t("accept.accept"))}</button></div>${downloads}`;
}

// --- sessions
async function renderSessions() {
  const table = $("#sessions-table");
  let list;
  try { list = await Api.get("/sessions"); } catch (e) { showError(e); return; }
  if (!list.length) { table.innerHTML = `<tr><td>${h(t("sessions.none"))}</td></tr>`; return; }
  table.innerHTML = `<thead><tr><th>${h(t("sessions.id"))}</th><th>${h(t("sessions.created"))}</th><th>${h(t("setup.robot_id"))} / ${h(t("setup.camera_id"))}</th><th>${h(t("setup.operator"))}</th><th>${h(t("sessions.state"))}</th><th></th></tr></thead><tbody>`
    + list.map((x) => `<tr class="${x.id === S.sessionId ? "selected" : ""}" data-session="${h(x.id)}"><td class="mono">${h(x.id)}${x.bundle_name ? `<div class="bundle-name" data-testid="bundle-name">⇪ ${h(x.bundle_name)}</div>` : ""}</td><td>${h(new Date(x.created_at * 1000).toLocaleString(I18n.lang))}</td>
      <td>${h(x.robot_id)} / ${h(x.camera_id)}</td><td>${h(x.operator || "—")}</td><td><span class="badge state-${h(x.state)}">${h(t(`state.${x.state}`))}</span></td>
      <td class="row-actions"><button class="btn primary" data-action="resume" data-id="${h(x.id)}">${h(t("sessions.resume"))}</button>
      <button class="btn danger" data-action="delete" data-id="${h(x.id)}">${h(t("sessions.delete"))}</button></td></tr>`).join("") + "</tbody>";
}

function showView(v) {
  if (v !== S.view) clearError(); // an error of one page is not the next page's
  S.view = v;
  if (v === "sessions") renderSessions();
  if (v === "history") History.render();
  render();
}

// ------------------------------------------------------------------ actions

function readPoint(prefix) {
  const vals = ["x", "y", "z"].map((a) => $(`#${prefix}${a}`).value.trim());
  if (vals.some((x) => x === "")) return null;
  return vals.map(Number);
}

function touchPath(phase, corner) {
  return `/sessions/${S.sessionId}/${phase === "calibration" ? "" : "verification/"}touches/${corner}`;
}
function stationPath(phase, name) {
  return `/sessions/${S.sessionId}/${phase === "calibration" ? "" : "verification/"}stations/${name}`;
}

function afterWrite(reply) {
  if (!reply) return;
  S.lastReply = reply;
  const { warnings, station_result, touch, became_stale, calibration, ...session } = reply;
  if (calibration) S.calibration = calibration;
  if (session && session.id) setSession(session);
}

async function doTouch(phase, corner, body, button) {
  const reply = await run(() => Api.put(touchPath(phase, corner), body, { ifMatch: S.session.revision }), button);
  if (reply) {
    // stay on this step to show the check; the next missing corner becomes the target
    S.step = phase === "calibration" ? "touch" : "vtouch";
    S.corner = null;
    afterWrite(reply);
    if (phase === "verification" && isSim()) refreshLive().then(render); // the board moved
  }
}

/** After a capture: its image and verdict stay in view as "last capture", the next station
 * opens (the selection goes back to the plan's next one). */
function stayOnCapture(phase, name) {
  S.lastCaptured[phase] = name;
  S.failed[phase] = null;
  S.step = null;
  if (phase === "calibration") S.station = null; else S.vstation = null;
}

const actions = {
  goto: (d) => { S.step = d.step; if (S.session && d.step === currentStep(S.session)) S.step = null; render(); $("#panel").scrollTop = 0; },
  corner: (d) => { S.corner = d.corner; render(); },
  station: (d) => { S[d.key] = d.name; render(); },
  retouch: (d) => { S.step = d.phase === "verification" ? "vtouch" : "touch"; S.corner = d.corner; render(); },
  recapture: (d) => { S.step = "capture"; S.station = d.name; render(); },
  create: async (d, b) => {
    const val = (id) => $(`#${id}`).value.trim();
    const checked = (n) => ($(`input[name="${n}"]:checked`) || {}).value;
    const body = {
      robot_id: val("robot_id") || null, camera_id: val("camera_id") || null, operator: val("operator") || null,
      tolerance_mm: Number(val("tolerance_mm")) || null, method: checked("method"), lift: checked("lift"), plan: checked("plan"),
      board: { cols: Number(val("board_cols")), rows: Number(val("board_rows")), spacing_mm: Number(val("board_spacing")), diameter_mm: Number(val("board_diameter")), polarity: defaultBoard().polarity },
    };
    for (const k of ["robot_repeatability_mm", "touch_sigma_mm"]) { const v = val(k); if (v !== "") body[k] = Number(v); }
    if (!body.operator) { showError(new Error(t("setup.operator_required"))); $("#operator").focus(); return; }
    const s = await run(() => Api.post("/sessions", body), b);
    if (s) { S.inputs = {}; S.calibration = null; setSession(s, { keepStep: false }); refreshLive(); }
  },
  "touch-sim": (d, b) => doTouch(d.phase, d.corner, { from_robot: true }, b),
  "touch-robot": (d, b) => doTouch(d.phase, d.corner, { from_robot: true }, b),
  "touch-typed": (d, b) => {
    const p = readPoint(d.phase === "calibration" ? "touch_" : "vtouch_");
    if (!p) { showError(new Error(t("touch.need_xyz"))); return; }
    doTouch(d.phase, d.corner, { base: p }, b);
  },
  // plays the PLC on the simulator: push the plan's TCP; the server captures on arrival
  "plc-sim": async (d, b) => {
    const robot = S.session.setup.robot_id || "default";
    S.station = null;
    const r = await run(() => Api.post("/robot/tcp", { tcp: JSON.parse(d.tcp), robot_id: robot }), b);
    if (r) { S.robotTcp = r; if (S.plan) S.plan.status = "settling"; render(); }
  },
  "sim-capture": async (d, b) => {
    // one action (the button stays busy throughout): go where the board is now (the first
    // verification touch moved it), then capture there
    const reply = await run(async () => {
      S.sim = await Api.get("/sim");
      const target = simTarget(d.phase, d.name) || JSON.parse(d.tcp);
      const moved = await Api.post("/sim/jog", { tcp: target });
      S.sim = moved; S.robotTcp = { tcp: moved.tcp, source: "sim" };
      return Api.put(stationPath(d.phase, d.name), { capture: true }, { ifMatch: S.session.revision });
    }, b);
    if (reply) { stayOnCapture(d.phase, d.name); afterWrite(reply); refreshLive(); }
  },
  "fix-mistake": () => { const b = $("#mistake-apply"); if (b) b.click(); },
  jog: async (d, b) => {
    const delta = [0, 0, 0];
    delta[Number(d.axis)] = Number(d.sign) * S.jogStep;
    const r = await run(() => Api.post("/sim/jog", { delta }), b);
    if (r) { S.sim = r; S.robotTcp = { tcp: r.tcp, source: "sim" }; updateLiveTcp(); }
  },
  "jog-step": (d) => { S.jogStep = Number(d.stepMm); render(); },
  "sim-centre": async (d, b) => {
    const st = await run(() => Api.get("/sim"), b);
    if (st) actions["sim-move"]({ tcp: JSON.stringify(st.suggested_tcp) }, b);
  },
  "sim-reset": async (d, b) => {
    if (!(await confirmDialog(t("sim.reset_confirm"), t("sim.reset")))) return;
    const r = await run(() => Api.post("/sim/reset", {}), b);
    if (r) { S.sim = r; S.robotTcp = { tcp: r.tcp, source: "sim" }; render(); }
  },
  "sim-move": async (d, b) => {
    const r = await run(() => Api.post("/sim/jog", { tcp: JSON.parse(d.tcp) }), b);
    if (r) { S.sim = r; S.robotTcp = { tcp: r.tcp, source: "sim" }; updateLiveTcp(); }
  },
  capture: async (d, b) => {
    const reply = await run(() => Api.put(stationPath(d.phase, d.name), { capture: true }, { ifMatch: S.session.revision }), b);
    if (reply) { stayOnCapture(d.phase, d.name); afterWrite(reply); refreshLive(); }
  },
  "fill-tcp": () => {
    if (!S.robotTcp) { showError(new Error(t("touch.no_tcp"))); return; }
    ["x", "y", "z"].forEach((a, i) => { const el = $(`#up_tcp_${a}`); el.value = S.robotTcp.tcp[i]; S.inputs[`up_tcp_${a}`] = el.value; });
  },
  "upload-station": async (d, b) => {
    const form = new FormData();
    form.append("image", S.upload.image, S.upload.image.name);
    form.append("cloud", S.upload.cloud, S.upload.cloud.name);
    const p = readPoint("up_tcp_");
    if (p) form.append("tcp", JSON.stringify(p));
    const prog = $("#station-progress");
    const reply = await run(() => Api.upload("PUT", stationPath(d.phase, d.name), form, (f) => setProgress(prog, f), { ifMatch: S.session.revision }), b);
    setProgress(prog, null);
    // a failed upload keeps the chosen files so nothing is lost; a good one clears them
    if (reply) { S.upload = { image: null, cloud: null }; stayOnCapture(d.phase, d.name); afterWrite(reply); }
  },
  solve: async (d, b) => {
    const checked = (n) => ($(`input[name="${n}"]:checked`) || {}).value;
    const sw = (k) => { const el = $(`#${k}`); return el ? el.checked : undefined; };
    const body = { method: checked("method"), lift: checked("lift"), correct_sensor_scale: sw("correct_sensor_scale"), correct_axes: sw("correct_axes") };
    const reply = await run(() => Api.post(`/sessions/${S.sessionId}/solve`, body, { ifMatch: S.session.revision }), b);
    if (reply) { S.step = "solve"; afterWrite(reply); }
  },
  verify: async (d, b) => {
    const reply = await run(() => Api.post(`/sessions/${S.sessionId}/verify`, {}, { ifMatch: S.session.revision }), b);
    if (reply) { S.step = "verify"; afterWrite(reply); }
  },
  accept: async (d, b) => {
    const body = { name: $("#cal_name").value.trim() || null, accepted_by: $("#accepted_by").value.trim() || null };
    if (!body.accepted_by) { showError(new Error(t("accept.by_required"))); $("#accepted_by").focus(); return; }
    const reply = await run(() => Api.post(`/sessions/${S.sessionId}/accept`, body, { ifMatch: S.session.revision }), b);
    if (reply) { S.step = "accept"; afterWrite(reply); }
  },
  "new-session": () => { setSession(null); S.view = "wizard"; render(); },
  resume: async (d, b) => {
    const s = await run(() => Api.get(`/sessions/${d.id}`), b);
    if (s) { S.calibration = null; setSession(s, { keepStep: false }); showView("wizard"); refreshLive(); }
  },
  delete: async (d, b) => {
    if (!(await confirmDialog(t("sessions.confirm_delete", { id: d.id })))) return;
    const r = await run(() => Api.del(`/sessions/${d.id}`), b);
    if (r) { if (d.id === S.sessionId) setSession(null); renderSessions(); }
  },
};

function setProgress(el, f) {
  if (!el) return;
  if (f == null) { el.hidden = true; return; }
  el.hidden = false;
  $(".bar", el).style.width = `${(100 * f).toFixed(0)}%`;
  $(".progress-text", el).textContent = f >= 1 ? t("upload.processing") : `${(100 * f).toFixed(0)} %`;
}

function confirmDialog(text, okLabel = null) {
  const dlg = $("#confirm-dialog");
  $("#confirm-text").textContent = text;
  I18n.apply(dlg);
  if (okLabel) $("#confirm-ok").textContent = okLabel;
  return new Promise((resolve) => {
    dlg.onclose = () => resolve(dlg.returnValue === "ok");
    dlg.showModal();
  });
}

let tokenPromise = null;
function askToken(body) {
  // one prompt at a time; the token is kept for this tab (sessionStorage)
  if (tokenPromise) return tokenPromise;
  const dlg = $("#token-dialog");
  I18n.apply(dlg);
  $("#token-input").value = "";
  tokenPromise = new Promise((resolve) => {
    dlg.onclose = () => { tokenPromise = null; resolve(dlg.returnValue === "ok" ? $("#token-input").value.trim() : null); };
    dlg.showModal();
  });
  return tokenPromise;
}

// ------------------------------------------------------------------ files: drag and drop

function classifyFile(f) {
  const n = f.name.toLowerCase();
  if (/\.(npy|npz|pcd|ply)$/.test(n) || /cloud.*\.tiff?$/.test(n)) return "cloud";
  if (/\.(png|tiff?|bmp|jpe?g)$/.test(n)) return "image";
  return null;
}

function takeStationFiles(files) {
  for (const f of files) {
    const kind = classifyFile(f);
    if (kind) S.upload[kind] = f;
  }
  render();
}

async function uploadBundle(file, name = file.name) {
  const prog = $("#bundle-progress");
  const out = $("#bundle-result");
  out.innerHTML = "";
  const reply = await run(() => Api.uploadRaw("POST", `/bundles?filename=${encodeURIComponent(name || "")}`, file, "application/zip", (f) => setProgress(prog, f)));
  setProgress(prog, null);
  if (reply && reply.id) {
    out.innerHTML = `<div class="verdict pass"><span class="verdict-word">✓</span><span>${h(t("offline.done", { id: reply.id }))}</span></div>`;
    S.calibration = null;
    setSession(reply, { keepStep: false });
    S.step = reply.verification && reply.verification.result ? "verify" : "solve";
    showView("wizard");
  }
}

// a session folder (picked or dropped) is packed as a zip here and sent like one (bundle_zip.js)
async function uploadBundleFolder(folder) {
  if (!folder.entries.length) { showError(new Error(t("offline.folder_empty", { name: folder.name }))); return; }
  uploadBundle(await BundleZip.pack(folder.entries), folder.name);
}

function wireDropzone(el, onFiles) {
  el.addEventListener("dragover", (e) => { e.preventDefault(); el.classList.add("over"); });
  el.addEventListener("dragleave", () => el.classList.remove("over"));
  el.addEventListener("drop", (e) => { e.preventDefault(); el.classList.remove("over"); onFiles(Array.from(e.dataTransfer.files), e.dataTransfer); });
}

// ------------------------------------------------------------------ start

function wire() {
  Mistake.wire({ session: () => S.session, run, afterWrite });
  document.addEventListener("click", (e) => {
    const b = e.target.closest("[data-action]");
    if (!b || b.disabled || S.busy) return;
    const fn = actions[b.dataset.action];
    if (fn) { e.preventDefault(); fn(b.dataset, b); }
  });
  document.addEventListener("input", (e) => {
    const el = e.target;
    if (el.dataset && el.dataset.keep) S.inputs[el.dataset.keep] = el.type === "radio" ? el.value : el.value;
    if (el.id && el.id.startsWith("board_")) updateBoardLinks();
  });
  // <details> keep their open state across re-renders ("toggle" does not bubble: capture it)
  document.addEventListener("toggle", (e) => {
    const key = e.target.dataset && e.target.dataset.openKey;
    if (key) S.open[key] = e.target.open;
  }, true);
  document.addEventListener("change", (e) => {
    const el = e.target;
    if (el.id === "board_paper") { S.inputs.board_paper = el.value; updateBoardLinks(); }
    if (el.dataset && el.dataset.switch) S.inputs[el.dataset.switch] = el.checked ? "1" : "0";
    if (el.id === "station-files") takeStationFiles(Array.from(el.files));
    if (el.id === "bundle-file" && el.files[0]) uploadBundle(el.files[0]);
    if (el.id === "bundle-folder" && el.files.length) { uploadBundleFolder(BundleZip.fromPicked(Array.from(el.files))); el.value = ""; }
  });
  // the station drop zone is re-rendered: delegate its drag events
  document.addEventListener("dragover", (e) => { const z = e.target.closest && e.target.closest("#station-drop"); if (z) { e.preventDefault(); z.classList.add("over"); } });
  document.addEventListener("drop", (e) => {
    const z = e.target.closest && e.target.closest("#station-drop");
    if (z) { e.preventDefault(); takeStationFiles(Array.from(e.dataTransfer.files)); }
  });
  wireDropzone($("#bundle-drop"), (files, dt) => {
    BundleZip.fromDrop(dt).then((folder) => (folder ? uploadBundleFolder(folder) : files[0] && uploadBundle(files[0])));
  });
  // a drop outside a zone must not navigate away from the wizard
  window.addEventListener("dragover", (e) => e.preventDefault());
  window.addEventListener("drop", (e) => e.preventDefault());
  $("#error-close").addEventListener("click", clearError);
  $("#nav-wizard").addEventListener("click", () => showView("wizard"));
  $("#nav-sessions").addEventListener("click", () => showView("sessions"));
  $("#nav-offline").addEventListener("click", () => showView("offline"));
  $("#nav-history").addEventListener("click", () => showView("history"));
  $("#sessions-new").addEventListener("click", () => { setSession(null); showView("wizard"); });
  $("#sessions-refresh").addEventListener("click", () => renderSessions());
  $("#lang-toggle").addEventListener("click", async () => {
    await I18n.set(I18n.lang === "en" ? "zh-CN" : "en");
    focusViewer(S.session ? S.session.id : null);  // the 3D view's labels follow the language
    render();
    if (S.view === "sessions") renderSessions();
    if (S.view === "history") History.render();
  });
  // viser's "Software WebGL rendering detected" notice covers the view on PCs without a GPU:
  // the relayed viewer is same-origin, so hide its notifications from here
  $("#viewer").addEventListener("load", hideViewerNotices);
}

function hideViewerNotices() {
  try {
    const doc = $("#viewer").contentDocument;
    if (!doc || !doc.head) return;
    const st = doc.createElement("style");
    st.textContent = ".mantine-Notifications-root{display:none!important}";
    doc.head.appendChild(st);
  } catch (e) { /* another origin: nothing to do */ }
}

async function main() {
  Object.assign(actions, History.actions);
  await I18n.init();
  Api.setTokenAsker(askToken);
  wire();
  render();
  try {
    [S.health, S.options] = await Promise.all([Api.get("/health"), Api.get("/options")]);
  } catch (e) {
    showError(e);
  }
  $("#viewer").src = "/viser/";
  connectEvents();
  await refreshLive();
  const saved = new URLSearchParams(location.search).get("session") || localStorage.getItem("gantrycal.session");
  if (saved) {
    try { await loadSession(saved); } catch (e) { localStorage.removeItem("gantrycal.session"); if (e.status !== 404) showError(e); }
  }
  if (S.session && S.session.state === "accepted" && S.session.calibration_id != null) {
    try { S.calibration = await Api.get(`/calibrations/${S.session.calibration_id}`); } catch (e) { /* optional */ }
  }
  render();
  document.body.dataset.ready = "1";
}

main();

/* Strings: the UI's own in frontend/i18n/<lang>.json, flat keys, "{name}" placeholders; the
 * server's sentences from the one catalog the server renders too (GET /api/v1/catalog/<lang>,
 * calib_core/catalog/), read as keys "msg.<code>" and "na.<code>". English is the fallback for
 * a missing key (a test checks both files have the same keys). */
"use strict";

const I18n = (() => {
  const LANGS = { en: "English", "zh-CN": "简体中文" };
  const KEY = "gantrycal.lang";
  const dicts = {};
  let lang = localStorage.getItem(KEY) || (navigator.language.startsWith("zh") ? "zh-CN" : "en");
  if (!LANGS[lang]) lang = "en";

  async function load(l) {
    if (!dicts[l]) {
      const [ui, cat] = await Promise.all([
        fetch(`i18n/${l}.json`).then((r) => r.json()),
        fetch(`/api/v1/catalog/${l}`).then((r) => (r.ok ? r.json() : {})).catch(() => ({})),
      ]);
      const d = { ...ui };
      for (const [code, tpl] of Object.entries(cat)) { d[`msg.${code}`] = tpl; d[`na.${code}`] = tpl; }
      dicts[l] = d;
    }
  }

  async function init() {
    await load("en");
    await load(lang);
    document.documentElement.lang = lang;
  }

  async function set(l) {
    await load(l);
    lang = l;
    localStorage.setItem(KEY, l);
    document.documentElement.lang = l;
  }

  function has(key) { return key in (dicts[lang] || {}) || key in (dicts.en || {}); }

  function t(key, params = {}) {
    let s = (dicts[lang] && dicts[lang][key]) ?? (dicts.en && dicts.en[key]) ?? key;
    return s.replace(/\{(\w+)\}/g, (m, k) => (params[k] ?? m));
  }

  const LIST_SEP = { en: ", ", "zh-CN": "、" };
  // "label: text" in the page's language (Chinese uses the full-width colon, no space)
  const COLON = { en: ": ", "zh-CN": "：" };
  function colon() { return COLON[lang] || ": "; }

  /** A sentence written by the server — ``{code | message_code, params, message}`` — in the
   * current language: the template ``<prefix>.<message_code || code>`` filled with ``params``
   * (lists joined, sub-sentences rendered), or the server's English ``message`` when there is
   * no template or a placeholder has no param (records from before params existed). */
  // the catalog marks commands and names as `code` (plain text for the CLI); on the page
  // they read as quoted words, not backticks
  function unticked(text) {
    return typeof text === "string" ? text.replace(/`([^`]+)`/g, "“$1”") : text;
  }

  function say(o, prefix = "msg") {
    return unticked(sayRaw(o, prefix));
  }

  function sayRaw(o, prefix) {
    if (o == null) return "";
    if (typeof o === "string") return o;
    const code = o.message_code || o.code;
    const key = `${prefix}.${code}`;
    if (!code || !has(key)) return o.message || "";
    const p = {};
    for (const [k, v] of Object.entries(o.params || {})) {
      p[k] = Array.isArray(v) ? v.join(LIST_SEP[lang] || ", ")
        : v && typeof v === "object" ? say(v) : v == null ? "" : String(v);
    }
    const tpl = (dicts[lang] && dicts[lang][key]) ?? dicts.en[key];
    const needed = [...tpl.matchAll(/\{(\w+)\}/g)].map((m) => m[1]);
    if (needed.some((k) => !(k in p))) return o.message || "";
    return t(key, p);
  }

  /** Sentences joined as one text ("; " / "；"). */
  function sayAll(items, prefix = "msg") {
    return (items || []).map((x) => say(x, prefix)).filter(Boolean).join(lang === "zh-CN" ? "；" : "; ");
  }

  /** Fill every [data-i18n] (text) and [data-i18n-placeholder] element under ``root``. */
  function apply(root = document) {
    root.querySelectorAll("[data-i18n]").forEach((el) => { el.textContent = t(el.dataset.i18n); });
    root.querySelectorAll("[data-i18n-placeholder]").forEach((el) => {
      el.placeholder = t(el.dataset.i18nPlaceholder);
    });
  }

  return { init, set, t, has, say, sayAll, apply, colon, get lang() { return lang; }, LANGS };
})();
const t = I18n.t;
const say = I18n.say;

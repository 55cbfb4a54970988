/* The one fetch wrapper. Every answer that is not 2xx becomes an ApiError carrying the
 * server's {code, message, hint, ...fields}; network failures become code "network". The UI
 * shows every ApiError in one place (app.js showError). A 401 asks for the token once per tab
 * (kept in sessionStorage) and retries the request. */
"use strict";

const Api = (() => {
  const BASE = "/api/v1";
  const TOKEN_KEY = "gantrycal.token";
  let askToken = null; // async () => token | null, set by the app

  class ApiError extends Error {
    constructor(status, body) {
      super((body && body.message) || `HTTP ${status}`);
      this.status = status;
      this.code = (body && body.code) || (status === 0 ? "network" : "http_error");
      this.hint = (body && body.hint) || "";
      this.body = body || {};
    }
  }

  function token() { return sessionStorage.getItem(TOKEN_KEY); }
  function setToken(t) {
    if (t) sessionStorage.setItem(TOKEN_KEY, t); else sessionStorage.removeItem(TOKEN_KEY);
  }

  function headersFor(opts) {
    const h = {};
    const t = token();
    if (t) h.Authorization = `Bearer ${t}`;
    if (opts.ifMatch != null) h["If-Match"] = String(opts.ifMatch);
    if (opts.json !== undefined) h["Content-Type"] = "application/json";
    if (opts.contentType) h["Content-Type"] = opts.contentType;
    return h;
  }

  function bodyFor(opts) {
    if (opts.json !== undefined) return JSON.stringify(opts.json);
    if (opts.form) return opts.form;
    if (opts.raw) return opts.raw;
    return undefined;
  }

  function parse(text) {
    if (!text) return null;
    try { return JSON.parse(text); } catch (e) { return { message: text.slice(0, 300) }; }
  }

  /** XMLHttpRequest, for uploads with a progress callback (fetch has no upload progress). */
  function xhr(method, url, opts) {
    return new Promise((resolve) => {
      const x = new XMLHttpRequest();
      x.open(method, url);
      for (const [k, v] of Object.entries(headersFor(opts))) x.setRequestHeader(k, v);
      x.upload.onprogress = (e) => { if (e.lengthComputable) opts.onProgress(e.loaded / e.total); };
      x.onload = () => resolve({ status: x.status, text: x.responseText });
      x.onerror = () => resolve({ status: 0, text: "" });
      x.send(bodyFor(opts));
    });
  }

  async function once(method, path, opts) {
    const url = path.startsWith("/") && !path.startsWith(BASE) && !opts.absolute ? BASE + path : path;
    if (opts.onProgress) return xhr(method, url, opts);
    try {
      const r = await fetch(url, { method, headers: headersFor(opts), body: bodyFor(opts) });
      if (opts.blob && r.ok) return { status: r.status, blob: await r.blob() };
      return { status: r.status, text: await r.text() };
    } catch (e) {
      return { status: 0, text: "" };
    }
  }

  async function request(method, path, opts = {}) {
    let r = await once(method, path, opts);
    if (r.status === 401 && askToken) {
      const t = await askToken(parse(r.text));
      if (t) {
        setToken(t);
        r = await once(method, path, opts);
      }
    }
    if (r.status === 403 && parse(r.text)?.code === "bad_token") setToken(null);
    if (r.status === 0) {
      throw new ApiError(0, { code: "network", message: "", hint: "" });
    }
    if (r.status < 200 || r.status >= 300) throw new ApiError(r.status, parse(r.text));
    if (r.blob) return r.blob;
    return parse(r.text);
  }

  return {
    ApiError,
    setTokenAsker(fn) { askToken = fn; },
    token, setToken,
    get: (p, o) => request("GET", p, o),
    post: (p, json, o = {}) => request("POST", p, { json, ...o }),
    put: (p, json, o = {}) => request("PUT", p, { json, ...o }),
    del: (p, o) => request("DELETE", p, o),
    upload: (method, p, form, onProgress, o = {}) => request(method, p, { form, onProgress, ...o }),
    uploadRaw: (method, p, raw, contentType, onProgress, o = {}) =>
      request(method, p, { raw, contentType, onProgress, ...o }),
    blob: (p) => request("GET", p, { blob: true }),
    base: BASE,
  };
})();

import { $, $$ } from "./dom.js";

// Shared API client and form helpers of the browser UI (every page talks to server/ through these).
export class ApiError extends Error {
  constructor(status, body) {
    super((body && body.detail) || `HTTP ${status}`);
    this.status = status;
    this.body = body || {};
    this.errors = (body && body.errors) || [];
  }
}

// The API key of a server run with LANECHANGE_API_KEY (server/security.py), kept for the browser session
// (sessionStorage) and sent as X-API-Key with every request; never put in a URL (issue 28 item 2). Links that
// open without headers (a recording's download, the rerun viewer) are signed when clicked: POST /api/links gives a
// short-lived token for that one recording (Links below). A 401 opens the key field (Key.ask).
const KEY_STORE = "lanechange.apiKey";
const KEY_HEADER = "X-API-Key";
export const Key = {
  required: false,
  listeners: [],
  get() { return sessionStorage.getItem(KEY_STORE) || ""; },
  onChange(fn) { this.listeners.push(fn); },

  // Store `key` (empty: forget it), ask the server whether it works and say so next to the field.
  async set(key) {
    if (key) sessionStorage.setItem(KEY_STORE, key);
    else sessionStorage.removeItem(KEY_STORE);
    for (const fn of this.listeners) fn(key);
    return this.check();
  },

  async check() {
    const out = await api("GET", "/api/auth");
    this.required = out.required;
    const status = $("#key-status");
    const form = $("#key-form");
    form.hidden = !out.required;
    form.dataset.ok = String(out.ok);
    status.classList.toggle("bad", out.required && !out.ok);
    status.textContent = !out.required ? "" : out.ok ? "key accepted"
      : this.get() ? "this key is wrong" : "this server needs an API key to run anything";
    return out;
  },

  // A request answered 401: show the field, say why, and put the cursor in it.
  ask(message) {
    const form = $("#key-form");
    form.hidden = false;
    form.dataset.ok = "false";
    $("#key-status").textContent = message;
    $("#key-status").classList.add("bad");
    $("#api-key").focus();
  },

  init() {
    $("#api-key").value = this.get();
    $("#key-form").addEventListener("submit", (e) => { e.preventDefault(); this.set($("#api-key").value.trim()); });
    this.check().catch(() => {});
    Links.init();
  },
};

// Recording links stay plain paths in the page; with a key set, a click on one asks the server for a signed URL
// (`path?token=...`, valid for minutes, opening that recording only) and opens that instead, so neither the key
// nor a lasting secret reaches the address bar, the history or the access log.
const RECORDING = /^\/api\/(episodes|jobs)\/.+\/recording\.rrd$/;
export const Links = {
  async sign(path) {
    const out = await api("POST", "/api/links", { paths: [path] });
    return out.links[0].url;
  },

  // The recording path a link opens (its own href, or the rerun viewer's ?url=), or null.
  target(a) {
    const url = new URL(a.href, location.href);
    if (url.origin !== location.origin) return null;
    if (RECORDING.test(url.pathname)) return { path: url.pathname, rerun: false };
    const inner = url.pathname.startsWith("/rerun/") && url.searchParams.get("url");
    if (!inner) return null;
    const rrd = new URL(inner, location.href);
    return rrd.origin === location.origin && RECORDING.test(rrd.pathname) ? { path: rrd.pathname, rerun: true } : null;
  },

  async open(a, t) {
    // A new tab must open within the click (a popup blocker ends one opened after an await); it gets its URL once
    // the link is signed.
    const tab = a.target === "_blank" ? window.open("", "_blank") : null;
    if (tab) tab.opener = null;
    try {
      const signed = await this.sign(t.path);
      const url = t.rerun ? "/rerun/?url=" + encodeURIComponent(location.origin + signed) : signed;
      if (tab) tab.location.href = url;
      else {
        const link = document.createElement("a");
        link.href = url;
        if (a.hasAttribute("download")) link.download = "";
        link.click();
      }
    } catch (err) {
      if (tab) tab.close();
    }
  },

  init() {
    document.addEventListener("click", (e) => {
      const a = e.target.closest && e.target.closest("a[href]");
      if (!a || !Key.get() || e.button !== 0) return;
      const t = this.target(a);
      if (!t) return;
      e.preventDefault();
      this.open(a, t);
    });
  },
};

export async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const key = Key.get();
  if (key) opts.headers[KEY_HEADER] = key;
  const res = await fetch(path, opts);
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { detail: text }; }
  if (!res.ok) {
    const err = new ApiError(res.status, data);
    if (res.status === 401) Key.ask(`${err.message}: enter this server's API key`);
    throw err;
  }
  return data;
}

export function clearErrors(form) {
  $$("[data-error-for]", form).forEach((el) => { el.textContent = ""; });
  $$(".invalid", form).forEach((el) => el.classList.remove("invalid"));
}

// Show the API's messages next to the fields they name; anything else under the form.
export function showErrors(form, err) {
  clearErrors(form);
  const items = err.errors && err.errors.length ? err.errors : [{ field: "body", message: err.message }];
  for (const item of items) {
    let field = item.field || "body";
    let slot = $(`[data-error-for="${CSS.escape(field)}"]`, form);
    // "lams.2" or "settings.iterations.x": fall back to the longest known prefix.
    while (!slot && field.includes(".")) {
      field = field.slice(0, field.lastIndexOf("."));
      slot = $(`[data-error-for="${CSS.escape(field)}"]`, form);
    }
    if (!slot) slot = $('[data-error-for="body"]', form);
    slot.textContent = (slot.textContent ? slot.textContent + "; " : "") + item.message;
    const input = $(`[data-field="${CSS.escape(field)}"]`, form);
    if (input) input.classList.add("invalid");
  }
}

export function numOrNull(v) {
  if (v === "" || v === null || v === undefined) return null;
  const x = Number(v);
  return Number.isFinite(x) ? x : v;
}

// The server's OpenAPI document, fetched once: the one source of the inputs' limits.
let openapi = null;
export async function openApi() {
  if (!openapi) openapi = api("GET", "/openapi.json");
  return openapi;
}

// Set min / max / step of a form's number inputs from the server's request models (their `data-field` names a
// property, "settings.x" a property of the nested model), so the browser says the server's limits before a request.
export async function applyLimits(form, models) {
  let doc;
  try { doc = await openApi(); } catch (e) { return; }
  const schemas = (doc.components && doc.components.schemas) || {};
  for (const input of $$("input[type=number][data-field]", form)) {
    const path = input.dataset.field.split(".");
    const model = path.length > 1 ? models[1] : models[0];
    const prop = ((schemas[model] || {}).properties || {})[path[path.length - 1]];
    if (!prop) continue;
    const branch = (prop.anyOf || [prop]).find((b) => b.type === "number" || b.type === "integer") || prop;
    if (branch.minimum !== undefined) input.min = String(branch.minimum);
    if (branch.maximum !== undefined) input.max = String(branch.maximum);
    else if (branch.type === "integer" && Number.isInteger(branch.exclusiveMaximum)) {
      input.max = String(BigInt(branch.exclusiveMaximum) - 1n); // an exclusive integer maximum, exact as a BigInt
    }
    if (branch.type === "integer") input.step = "1";
    const range = [input.min && `≥ ${input.min}`, input.max && `≤ ${input.max}`].filter(Boolean).join(", ");
    if (range) input.title = `server limits: ${range}`;
  }
}

// Every number input of a form outside the min / max the server stated (applyLimits), or empty where the server
// needs a number: all of them at once, in the API's error shape, before a request is sent.
export function limitErrors(form) {
  const errors = [];
  for (const input of $$("input[type=number][data-field]", form)) {
    const field = input.dataset.field;
    const v = input.value.trim();
    if (v === "") {
      if (input.required) errors.push({ field, message: "Input should be a valid number (it is empty)" });
      continue;
    }
    // The server's limits in the server's words (pydantic's), so the form reads the same either way.
    const x = Number(v);
    if (!Number.isFinite(x)) errors.push({ field, message: "Input should be a valid number" });
    else if (input.max !== "" && x > Number(input.max)) {
      errors.push({ field, message: `Input should be less than or equal to ${input.max} (this server's limit)` });
    } else if (input.min !== "" && x < Number(input.min)) {
      errors.push({ field, message: `Input should be greater than or equal to ${input.min}` });
    } else if (input.step === "1" && !Number.isInteger(x)) errors.push({ field, message: "Input should be a valid integer" });
  }
  return errors;
}

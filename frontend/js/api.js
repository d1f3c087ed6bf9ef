// Same-origin REST helpers. Cookie logins need the CSRF token echoed on state-changing requests
// (double submit: the knee_csrf cookie holds it); a 401 sends the user to the login page.
// A watcher with a share link (?share=TOKEN in the page address) sends it as X-Share-Token on REST and
// ?share= on WebSockets instead, and is never sent to the login page: a 401 then means the link ended.

export const $ = (sel, root = document) => root.querySelector(sel);

/** The share-link token of this page (?share=), or null for a signed-in user. */
export const SHARE = new URLSearchParams(location.search).get("share") || null;

/** Called (once per 401) when the share link was revoked or expired; the page sets it. */
export const shareEnded = { handler: null };

/** `path` with the share token as a ?share= query parameter (WebSockets, iframes), when there is one. */
export function withShare(path) {
  if (!SHARE) return path;
  return `${path}${path.includes("?") ? "&" : "?"}share=${encodeURIComponent(SHARE)}`;
}

function cookie(name) {
  const hit = document.cookie.split("; ").find((c) => c.startsWith(name + "="));
  return hit ? decodeURIComponent(hit.slice(name.length + 1)) : null;
}

export function authHeaders(method) {
  const h = {};
  if (SHARE) {
    h["X-Share-Token"] = SHARE;
    return h;
  }
  const csrf = cookie("knee_csrf");
  if (csrf && method !== "GET" && method !== "HEAD") h["X-CSRF-Token"] = csrf;
  return h;
}

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
  }
}

export function toLogin() {
  const next = encodeURIComponent(location.pathname + location.search);
  location.href = `/login.html?next=${next}`;
}

/** End this login (the server deletes the token and both cookies), then show the login page. */
export async function logout() {
  try {
    await api("POST", "/api/auth/logout");
  } finally {
    location.href = "/login.html";
  }
}

/** Wire the header's "Log out" button (hidden for a share-link watcher, who has no login). */
export function setUpLogout() {
  const button = $("#logout");
  if (!button) return;
  if (SHARE) {
    button.hidden = true;
    return;
  }
  button.addEventListener("click", () => logout().catch(() => {}));
}

export async function api(method, path, body) {
  const init = { method, headers: authHeaders(method), credentials: "same-origin" };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const r = await fetch(path, init);
  if (r.status === 401) {
    if (SHARE) {
      if (shareEnded.handler) shareEnded.handler();
      throw new ApiError(401, "the share link has expired or was revoked");
    }
    toLogin();
    throw new ApiError(401, "please log in");
  }
  if (r.status === 204) return null;
  const data = r.headers.get("content-type")?.includes("json") ? await r.json() : await r.text();
  if (!r.ok) throw new ApiError(r.status, (data && data.detail) || `HTTP ${r.status}`);
  return data;
}

/** POST a multipart form with upload progress (fetch cannot report it): resolves to the JSON body. */
export function uploadWithProgress(path, form, onProgress) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", path);
    for (const [k, v] of Object.entries(authHeaders("POST"))) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (ev) => {
      if (ev.lengthComputable) onProgress(ev.loaded / ev.total);
    };
    xhr.onload = () => {
      if (xhr.status === 401) {
        toLogin();
        return reject(new ApiError(401, "please log in"));
      }
      let data = null;
      try {
        data = JSON.parse(xhr.responseText);
      } catch {
        data = { detail: xhr.responseText };
      }
      if (xhr.status >= 200 && xhr.status < 300) resolve(data);
      else reject(new ApiError(xhr.status, (data && data.detail) || `HTTP ${xhr.status}`));
    };
    xhr.onerror = () => reject(new ApiError(0, "network error during the upload"));
    xhr.send(form);
  });
}

export function wsUrl(path) {
  return `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${path}`;
}

export function fmt(x, digits = 1) {
  if (x === null || x === undefined || Number.isNaN(x)) return "–";
  const s = Number(x).toFixed(digits);
  return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s; // no "-0"
}

/** ms since the epoch of a server time: a time without a zone is UTC (SQLite drops the offset). */
export function parseTime(iso) {
  if (typeof iso !== "string") return Number(iso);
  return Date.parse(/([zZ]|[+-]\d\d:?\d\d)$/.test(iso) ? iso : `${iso}Z`);
}

export function fmtDate(iso) {
  if (!iso) return "–";
  const d = new Date(parseTime(iso));
  return d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
}

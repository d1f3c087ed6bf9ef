// The login page: POST /api/auth/login sets the HttpOnly session cookie and the knee_csrf cookie that
// api.js echoes in X-CSRF-Token; then go back to where the user came from (?next=, same origin only).

function nextUrl() {
  const next = new URLSearchParams(location.search).get("next") || "/";
  // Only a path on this server: never an absolute or protocol-relative URL (open redirect).
  return next.startsWith("/") && !next.startsWith("//") ? next : "/";
}

async function login(ev) {
  ev.preventDefault();
  const form = ev.target;
  const error = document.getElementById("error");
  error.textContent = "";
  const body = { username: form.username.value, password: form.password.value };
  const r = await fetch("/api/auth/login", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    credentials: "same-origin",
    body: JSON.stringify(body),
  });
  if (r.ok) {
    location.href = nextUrl();
    return;
  }
  const data = await r.json().catch(() => ({}));
  error.textContent = r.status === 429 ? data.detail : r.status === 401 ? "Wrong username or password." : (data.detail || `HTTP ${r.status}`);
}

document.getElementById("login").addEventListener("submit", login);

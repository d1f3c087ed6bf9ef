// Sessions page: start a session (simulator / serial / upload), list subjects and sessions, ROM trends.
import { $, api, el, fmt, fmtDate, parseTime, setUpLogout, uploadWithProgress, wsUrl } from "./api.js";

const NEW_SUBJECT = "__new__";
const DAY = 86400;
const ENDED = new Set(["stopped", "completed", "failed"]);
const form = $("#new-session");
const errorBox = $("#form-error");
let trendPlots = [];

/** A share link (/?session=ID&share=TOKEN) opens that session's page in watch-only mode at once. */
function shareTarget() {
  const q = new URLSearchParams(location.search);
  const sid = q.get("session");
  if (!q.get("share") || !/^\d+$/.test(sid || "")) return null;
  q.delete("session");
  return `/sessions/${sid}?${q}`;
}
const SHARE_TARGET = shareTarget();

function sourceKind() {
  return form.querySelector('input[name="source"]:checked').value;
}

function syncForm() {
  const kind = sourceKind();
  $("#serial-fields").hidden = kind !== "serial";
  $("#upload-fields").hidden = kind !== "upload";
  const isNew = $("#subject").value === NEW_SUBJECT;
  $("#new-subject").hidden = !isNew;
  $("#new-subject-leg").hidden = !isNew;
  $("#start").textContent = kind === "upload" ? "Upload and process" : "Start session";
}

async function subjectId() {
  const v = $("#subject").value;
  if (v === "") return null;
  if (v !== NEW_SUBJECT) return Number(v);
  const code = $("#subject-code").value.trim();
  if (!code) throw new Error("Enter a code for the new subject.");
  const s = await api("POST", "/api/subjects", { code, leg: $("#subject-leg").value });
  return s.id;
}

function setProgress(label, frac) {
  $("#progress-box").hidden = false;
  $("#progress-label").textContent = label;
  $("#progress").value = Math.round(100 * Math.max(0, Math.min(1, frac)));
  $("#progress-text").textContent = `${label} ${Math.round(100 * frac)} %`;
}

/** Follow an uploaded recording's processing on its WebSocket until it ends, then open its results. */
function followProcessing(session) {
  const open = () => (location.href = `/sessions/${session.id}`);
  if (ENDED.has(session.status)) return open();
  setProgress("Processing…", 0);
  const ws = new WebSocket(wsUrl(`/ws/sessions/${session.id}?format=json`));
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type !== "status") return;
    if (m.source && typeof m.source.progress === "number") setProgress("Processing…", m.source.progress);
    if (ENDED.has(m.status)) {
      setProgress("Processing…", 1);
      ws.close();
      open();
    }
  };
  ws.onclose = () => setTimeout(open, 300);
}

async function submit(ev) {
  ev.preventDefault();
  errorBox.textContent = "";
  const button = $("#start");
  button.disabled = true;
  try {
    const subject_id = await subjectId();
    const exercise = $("#exercise").value;
    const kind = sourceKind();
    if (kind === "upload") {
      const file = $("#file").files[0];
      if (!file) throw new Error("Choose a recording file (CSV) to upload.");
      const fd = new FormData();
      fd.append("file", file);
      fd.append("exercise", exercise);
      if (subject_id !== null) fd.append("subject_id", String(subject_id));
      fd.append("realtime", $("#realtime").checked ? "true" : "false");
      setProgress("Uploading…", 0);
      const session = await uploadWithProgress("/api/recordings", fd, (f) => setProgress("Uploading…", f));
      followProcessing(session);
      return;
    }
    const source =
      kind === "serial"
        ? { kind: "serial", url: $("#serial-url").value.trim(), baudrate: Number($("#baud").value) }
        : { kind: "simulator" };
    if (kind === "serial" && !source.url) throw new Error("Enter the serial port, e.g. /dev/ttyUSB0.");
    const session = await api("POST", "/api/sessions?start=true", { exercise, subject_id, source });
    location.href = `/sessions/${session.id}`;
  } catch (err) {
    errorBox.textContent = err.message;
    $("#progress-box").hidden = true;
    button.disabled = false;
  }
}

function romText(s) {
  const live = s.live || {};
  const lo = s.rom_min_deg ?? live.rom_min_deg;
  const hi = s.rom_max_deg ?? live.rom_max_deg;
  if (lo === null || lo === undefined) return "–";
  return `${fmt(lo, 0)}° … ${fmt(hi, 0)}° (${fmt(hi - lo, 0)}°)`;
}

function sessionRow(s) {
  const reps = s.reps ?? (s.live ? s.live.reps : null);
  const del = el("button", {
    class: "danger",
    type: "button",
    "data-testid": `delete-${s.id}`,
    "aria-label": `Delete session ${s.id}`,
    disabled: s.status === "running",
    text: "Delete",
    onclick: async () => {
      const n = s.n_samples;
      if (!confirm(`Delete session ${s.id} (${s.exercise}, ${n} samples)? This cannot be undone.`)) return;
      try {
        await api("DELETE", `/api/sessions/${s.id}?confirm=true`);
        await load();
      } catch (err) {
        $("#list-status").textContent = `Could not delete session ${s.id}: ${err.message}`;
      }
    },
  });
  return el(
    "tr",
    { "data-session-id": String(s.id) },
    el("td", {}, el("a", { href: `/sessions/${s.id}`, text: `#${s.id}` })),
    el("td", { text: fmtDate(s.started_at || s.created_at) }),
    el("td", { text: s.exercise }),
    el("td", { text: s.source_kind === "replay" ? `upload${s.source.filename ? ": " + s.source.filename : ""}` : s.source_kind }),
    el("td", {}, el("span", { class: `badge ${s.status}`, text: s.status })),
    el("td", { class: "num", text: romText(s) }),
    el("td", { class: "num", text: reps === null || reps === undefined ? "–" : String(reps) }),
    el(
      "td",
      { class: "actions" },
      el("a", { class: "button", href: `/sessions/${s.id}`, "aria-label": `Open session ${s.id}`, text: "Open" }),
      el("a", {
        class: "button secondary",
        href: `/api/sessions/${s.id}/export.csv`,
        download: `session-${s.id}.csv`,
        "aria-label": `Export session ${s.id} as CSV`,
        text: "CSV",
      }),
      el("a", {
        class: "button secondary",
        href: `/api/sessions/${s.id}/export.json`,
        download: `session-${s.id}.json`,
        "aria-label": `Export session ${s.id} as JSON`,
        text: "JSON",
      }),
      del,
    ),
  );
}

/** ROM across a subject's finished sessions, oldest first: min, max and range per session. */
function trendChart(container, sessions, title) {
  const done = sessions
    .filter((s) => s.rom_min_deg !== null && s.rom_max_deg !== null)
    .map((s) => ({ t: parseTime(s.started_at || s.created_at) / 1000, lo: s.rom_min_deg, hi: s.rom_max_deg }))
    .sort((a, b) => a.t - b.t);
  if (done.length === 0) {
    container.append(el("p", { class: "muted", text: "ROM trend: no finished session yet." }));
    return;
  }
  const box = el("div", { class: "trend", role: "img", "aria-label": `${title}: ${done
    .map((d) => `${fmt(d.hi - d.lo, 0)}°`)
    .join(", ")}` });
  container.append(box);
  const data = [done.map((d) => d.t), done.map((d) => d.hi - d.lo), done.map((d) => d.lo), done.map((d) => d.hi)];
  const width = Math.max(320, Math.min(900, container.clientWidth || 800));
  const pts = { show: true, size: 9 };
  trendPlots.push(
    new uPlot(
      {
        title,
        width,
        height: 220,
        legend: { live: false },
        scales: {
          // at least a day either side, so one or two sessions do not stretch the axis over years
          x: { time: true, range: (_u, lo, hi) => (hi - lo < 2 * DAY ? [lo - DAY, hi + DAY] : [lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)]) },
          y: { range: (_u, lo, hi) => [Math.min(0, Math.floor(lo / 10) * 10 - 10), Math.max(120, Math.ceil(hi / 10) * 10 + 10)] },
        },
        axes: [{}, { label: "degrees", size: 60 }],
        series: [
          {},
          { label: "ROM range °", stroke: "#195aa0", width: 3, points: pts },
          { label: "min °", stroke: "#8a5a00", width: 1.5, dash: [6, 4], points: pts },
          { label: "max °", stroke: "#146c2e", width: 1.5, dash: [6, 4], points: pts },
        ],
      },
      data,
      box,
    ),
  );
}

function subjectSection(title, subtitle, sessions, key) {
  const sec = el("section", { class: "card", "aria-label": title, "data-subject": key });
  sec.append(
    el("div", { class: "subject-head" }, el("h3", { text: title, style: "margin:0" }), el("span", { class: "muted", text: subtitle })),
  );
  trendChart(sec, sessions, `ROM trend · ${title}`);
  const table = el(
    "table",
    {},
    el("caption", { class: "sr-only", text: `Sessions of ${title}` }),
    el(
      "thead",
      {},
      el("tr", {}, ...["Session", "Date", "Exercise", "Source", "Status", "ROM", "Reps", "Actions"].map((h) => el("th", { scope: "col", text: h }))),
    ),
    el("tbody", {}, ...sessions.map(sessionRow)),
  );
  sec.append(table);
  return sec;
}

async function load() {
  const [subjects, sessions] = await Promise.all([api("GET", "/api/subjects?limit=1000"), api("GET", "/api/sessions?limit=1000")]);
  const select = $("#subject");
  const keep = select.value;
  select.replaceChildren(
    el("option", { value: "", text: "— no subject —" }),
    ...subjects.map((s) => el("option", { value: String(s.id), text: `${s.code} (${s.leg} leg)` })),
    el("option", { value: NEW_SUBJECT, text: "+ New subject…" }),
  );
  if ([...select.options].some((o) => o.value === keep)) select.value = keep;
  syncForm();
  trendPlots.forEach((p) => p.destroy());
  trendPlots = [];
  const box = $("#subjects");
  box.replaceChildren();
  for (const subj of subjects) {
    const mine = sessions.filter((s) => s.subject_id === subj.id);
    box.append(subjectSection(`Subject ${subj.code}`, `${subj.leg} leg · ${mine.length} session(s)`, mine, String(subj.id)));
  }
  const orphans = sessions.filter((s) => s.subject_id === null);
  if (orphans.length) box.append(subjectSection("No subject", `${orphans.length} session(s)`, orphans, "none"));
  $("#list-status").textContent = sessions.length ? `${sessions.length} session(s)` : "No sessions yet: start one above.";
}

if (SHARE_TARGET) {
  document.body.hidden = true;
  location.replace(SHARE_TARGET); // no lists for a share link: never load them (nor go to the login page)
} else {
  setUpLogout();
  form.addEventListener("submit", submit);
  form.addEventListener("change", syncForm);
  syncForm();
  load().catch((err) => ($("#list-status").textContent = `Could not load the sessions: ${err.message}`));
}

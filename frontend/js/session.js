// Live session page (/sessions/{id}): big angle, live charts at the full sample rate, ROM and reps,
// zero pose, start/stop, source health, knee-axis convergence, particle cloud and the viser 3-D view.
// A finished session (or a processed upload) shows its results: angle over time, ROM, axis, events.
// Frames arrive on /ws/sessions/{id} in the binary layout of docs/websocket.md.
// A signed-in clinician can share a live session read-only (expiring, revocable links); opened with
// ?share=TOKEN the page is watch-only: no zero pose, stop, export or share controls, and when the link
// expires or is revoked (the stream closes with 4401) the page says so instead of freezing.
import {
  $, SHARE, api, el, fmt, fmtDate, parseTime, setUpLogout, shareEnded, toLogin, withShare, wsUrl,
} from "./api.js";

const SID = Number(location.pathname.match(/\/sessions\/(\d+)/)?.[1]);
const WINDOW_S = 15; // live angle chart span
const AXIS_EVERY = 10; // one axis point per 10 samples (10 Hz at 100 Hz)
const AXIS_KEEP = 1200; // 2 min of axis points
const STALE_S = 1.0; // "no data" alert after this long without a sample
const ENDED = new Set(["stopped", "completed", "failed"]);
const FRAME = 184;
const PARTICLE = 28;
const SHAREABLE = new Set(["created", "running"]);
const LINK_ENDED = 4401; // the stream's close code when the login or share link ended
const TOO_SLOW = 4408; // the server closed a viewer that stayed behind: reconnecting resyncs to live

const state = {
  session: null,
  live: false,
  ws: null,
  t: [],
  angle: [],
  axT: [],
  ax: [[], [], [], [], [], []], // j1 x y z, j2 x y z
  axSpread: [],
  last: null, // newest frame
  lastIndex: -1,
  gaps: 0,
  viewerDropped: 0,
  dirty: false,
  axisDirty: false,
  status: null,
  samples: null,
  rate: null,
  counters: {},
  reps: null,
  particles: null,
  ended: false, // the share link ended (watch-only mode)
};
const charts = {};

// --- charts --------------------------------------------------------------------------------------

function width(id) {
  return Math.max(300, $(id).clientWidth || 600);
}

function makeCharts(liveMode) {
  for (const c of Object.values(charts)) c.destroy();
  const axisX = { label: "session time, s", size: 42 };
  charts.angle = new uPlot(
    {
      width: width("#angle-chart"),
      height: 300,
      legend: { show: false },
      cursor: { show: !liveMode },
      scales: { x: { time: false }, y: { auto: true } },
      axes: [axisX, { label: "flexion °", size: 60 }],
      series: [{}, { label: "angle °", stroke: "#195aa0", width: 2.5, points: { show: false } }],
    },
    [[], []],
    $("#angle-chart"),
  );
  const comp = (name) => ({
    width: width("#j1-chart"),
    height: 170,
    title: `${name} components`,
    cursor: { show: !liveMode },
    legend: { live: !liveMode },
    scales: { x: { time: false }, y: { range: [-1.05, 1.05] } },
    axes: [axisX, { size: 50 }],
    series: [
      {},
      { label: `${name} x`, stroke: "#b3261e", width: 2 },
      { label: `${name} y`, stroke: "#146c2e", width: 2 },
      { label: `${name} z`, stroke: "#195aa0", width: 2 },
    ],
  });
  if (liveMode) {
    charts.j1 = new uPlot(comp("j1"), [[], [], [], []], $("#j1-chart"));
    charts.j2 = new uPlot(comp("j2"), [[], [], [], []], $("#j2-chart"));
  } else {
    delete charts.j1;
    delete charts.j2;
  }
  charts.spread = new uPlot(
    {
      width: width("#spread-chart"),
      height: 150,
      title: "axis spread",
      legend: { show: false },
      cursor: { show: !liveMode },
      scales: { x: { time: false }, y: { range: (_u, _lo, hi) => [0, Math.max(5, Math.ceil(hi || 0))] } },
      axes: [axisX, { label: "°", size: 50 }],
      series: [{}, { label: "spread °", stroke: "#8a5a00", width: 2 }],
    },
    [[], []],
    $("#spread-chart"),
  );
}

window.addEventListener("resize", () => {
  if (charts.angle) charts.angle.setSize({ width: width("#angle-chart"), height: 300 });
  for (const k of ["j1", "j2"]) if (charts[k]) charts[k].setSize({ width: width("#j1-chart"), height: 170 });
  if (charts.spread) charts.spread.setSize({ width: width("#spread-chart"), height: 150 });
});

// --- frames --------------------------------------------------------------------------------------

function onAngles(dv) {
  const n = dv.getUint32(4, true);
  for (let k = 0; k < n; k++) {
    const o = 8 + FRAME * k;
    const index = dv.getUint32(o + 168, true);
    if (index <= state.lastIndex) continue;
    if (state.lastIndex >= 0 && index > state.lastIndex + 1) state.gaps += index - state.lastIndex - 1;
    state.lastIndex = index;
    const t = dv.getFloat64(o, true);
    const f = {
      t,
      tWall: dv.getFloat64(o + 8, true),
      angle: dv.getFloat64(o + 16, true),
      j1: [dv.getFloat64(o + 24, true), dv.getFloat64(o + 32, true), dv.getFloat64(o + 40, true)],
      j2: [dv.getFloat64(o + 48, true), dv.getFloat64(o + 56, true), dv.getFloat64(o + 64, true)],
      spread: dv.getFloat64(o + 72, true),
      romMin: dv.getFloat64(o + 80, true),
      romMax: dv.getFloat64(o + 88, true),
      bias: dv.getFloat64(o + 96, true),
      reps: dv.getUint32(o + 172, true),
      flags: dv.getUint32(o + 176, true),
    };
    state.t.push(t);
    state.angle.push(Number.isNaN(f.angle) ? null : f.angle);
    if (index % AXIS_EVERY === 0) {
      state.axT.push(t);
      for (let i = 0; i < 3; i++) {
        state.ax[i].push(f.j1[i]);
        state.ax[3 + i].push(f.j2[i]);
      }
      state.axSpread.push(Number.isNaN(f.spread) ? null : f.spread);
      state.axisDirty = true;
    }
    state.last = f;
  }
  state.dirty = true;
}

function onParticles(dv) {
  const n = dv.getUint32(4, true);
  const j1 = [];
  const j2 = [];
  const w = [];
  for (let k = 0; k < n; k++) {
    const o = 16 + PARTICLE * k;
    j1.push([dv.getFloat32(o, true), dv.getFloat32(o + 4, true), dv.getFloat32(o + 8, true)]);
    j2.push([dv.getFloat32(o + 12, true), dv.getFloat32(o + 16, true), dv.getFloat32(o + 20, true)]);
    w.push(dv.getFloat32(o + 24, true));
  }
  state.particles = { j1, j2, w };
  drawCloud($("#cloud-j1"), j1, w);
  drawCloud($("#cloud-j2"), j2, w);
  $("#particle-count").textContent = `(${n} particles)`;
}

// --- particle cloud: each particle's angle from the weighted mean axis, on its tangent plane -----

const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => {
  const n = Math.hypot(a[0], a[1], a[2]) || 1;
  return [a[0] / n, a[1] / n, a[2] / n];
};

function drawCloud(canvas, vs, w) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width;
  ctx.clearRect(0, 0, W, W);
  if (!vs.length) return;
  const ref = vs[w.indexOf(Math.max(...w))];
  const al = vs.map((v) => (dot(v, ref) < 0 ? [-v[0], -v[1], -v[2]] : v)); // the axis sign is arbitrary
  const m = norm(al.reduce((s, v, i) => [s[0] + w[i] * v[0], s[1] + w[i] * v[1], s[2] + w[i] * v[2]], [0, 0, 0]));
  const helper = Math.abs(m[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
  const e1 = norm(cross(m, helper));
  const e2 = cross(m, e1);
  const deg = 180 / Math.PI;
  const pts = al.map((v) => [Math.atan2(dot(v, e1), dot(v, m)) * deg, Math.atan2(dot(v, e2), dot(v, m)) * deg]);
  const extent = Math.max(2, ...pts.map((p) => Math.max(Math.abs(p[0]), Math.abs(p[1]))));
  const scale = [2, 5, 10, 20, 45, 90, 180].find((s) => s >= extent) || 180;
  const px = (d) => W / 2 + (d / scale) * (W / 2 - 20);
  ctx.strokeStyle = "#c9d1d9";
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(W / 2, 10);
  ctx.lineTo(W / 2, W - 10);
  ctx.moveTo(10, W / 2);
  ctx.lineTo(W - 10, W / 2);
  ctx.stroke();
  ctx.beginPath();
  ctx.arc(W / 2, W / 2, (W / 2 - 20) / 2, 0, 2 * Math.PI);
  ctx.stroke();
  const wmax = Math.max(...w) || 1;
  for (let i = 0; i < pts.length; i++) {
    ctx.fillStyle = `rgba(230, 110, 20, ${0.25 + 0.75 * (w[i] / wmax)})`;
    ctx.beginPath();
    ctx.arc(px(pts[i][0]), W - px(pts[i][1]), 6, 0, 2 * Math.PI);
    ctx.fill();
  }
  ctx.fillStyle = "#111820";
  ctx.font = "bold 26px system-ui, sans-serif";
  ctx.fillText(`±${scale}°`, 14, 34);
  ctx.fillText(`circle ${scale / 2}°`, 14, W - 16);
}

// --- rendering (once per animation frame) ---------------------------------------------------------

function trim(arrays, keepFrom) {
  if (keepFrom > 0) for (const a of arrays) a.splice(0, keepFrom);
}

function render() {
  const f = state.last;
  if (state.dirty && f) {
    state.dirty = false;
    const tEnd = state.t[state.t.length - 1];
    let cut = 0;
    while (cut < state.t.length && state.t[cut] < tEnd - WINDOW_S) cut++;
    trim([state.t, state.angle], cut);
    charts.angle.setData([state.t, state.angle]);
    setText("#angle", fmt(f.angle, 0));
    showAngleState(f.flags);
    setText("#rom-min", fmt(nan(f.romMin), 0));
    setText("#rom-max", fmt(nan(f.romMax), 0));
    setText("#rom-range", Number.isNaN(f.romMin) ? "–" : fmt(f.romMax - f.romMin, 0));
    setText("#reps", String(f.reps));
    setText("#bias", fmt(nan(f.bias), 1));
    setText("#spread", fmt(nan(f.spread), 1));
    if (state.reps !== null && f.reps > state.reps) announce(`${f.reps} repetitions`);
    state.reps = f.reps;
  }
  if (state.axisDirty && state.live) {
    state.axisDirty = false;
    trim([state.axT, ...state.ax, state.axSpread], Math.max(0, state.axT.length - AXIS_KEEP));
    charts.j1.setData([state.axT, state.ax[0], state.ax[1], state.ax[2]]);
    charts.j2.setData([state.axT, state.ax[3], state.ax[4], state.ax[5]]);
    charts.spread.setData([state.axT, state.axSpread]);
  }
  if (state.live) requestAnimationFrame(render);
}

const nan = (x) => (Number.isNaN(x) ? null : x);

// frame flags (docs/websocket.md): bit 0 converged, bit 2 zero pending (after a sensor slip)
const FLAG_CONVERGED = 1;
const FLAG_ZERO_PENDING = 4;

/** How far the shown angle can be trusted: the axis still searched, the zero re-found, or tracking. */
function showAngleState(flags) {
  let text = "tracking";
  let kind = "ok";
  if (flags & FLAG_ZERO_PENDING) {
    text = "sensor moved: re-finding zero";
    kind = "warn";
  } else if (!(flags & FLAG_CONVERGED)) {
    text = "finding knee axis";
    kind = "warn";
  }
  const b = $("#angle-state");
  b.hidden = false;
  if (b.textContent !== text) {
    b.textContent = text;
    b.className = `badge ${kind}`;
    $("#angle").classList.toggle("unsure", kind !== "ok");
  }
}

function setText(sel, text) {
  const e = $(sel);
  if (e.textContent !== text) e.textContent = text;
}

function announce(text) {
  $("#announce").textContent = text;
}

// --- source health (1 Hz status messages + a 4 Hz age check) --------------------------------------

const BAD_KEYS = ["garbage", "bad_checksum", "bad_field_count", "bad_number", "non_finite", "out_of_order", "overlong", "partial"];

function onStatus(m) {
  setStatus(m.status);
  if (m.viewer) state.viewerDropped = m.viewer.dropped_frames;
  if (m.source) {
    const now = performance.now() / 1000;
    const s = m.source.samples;
    if (typeof s === "number") {
      if (state.samples !== null && now > state.samples.at) state.rate = (s - state.samples.n) / (now - state.samples.at);
      state.samples = { n: s, at: now };
      setText("#samples", String(s));
    }
    state.counters = m.source;
    const bad = BAD_KEYS.reduce((acc, k) => acc + (m.source[k] || 0), 0);
    setText("#bad-lines", BAD_KEYS.some((k) => k in m.source) ? String(bad) : "0 (no serial line)");
    if ("connected" in m.source) {
      setText("#connection", m.source.connected ? "connected" : `disconnected${m.source.last_error ? ": " + m.source.last_error : ""}`);
    } else if ("progress" in m.source) {
      setText("#connection", `replay ${Math.round(100 * m.source.progress)} %`);
    } else {
      setText("#connection", "simulated");
    }
  }
  setText("#rate", state.rate === null ? "–" : fmt(state.rate, 0));
  setText("#dropped", String(state.gaps + 0));
  if (ENDED.has(m.status) && state.live) {
    announce(`Session ${m.status}`);
    showResults();
  }
}

function healthTick() {
  if (!state.live) return;
  const f = state.last;
  const stale = $("#stale");
  if (!f) {
    setText("#age", "–");
    return;
  }
  const age = Math.max(0, Date.now() / 1000 - f.tWall);
  setText("#age", fmt(age, 1));
  $("#age").parentElement.classList.toggle("error", age > STALE_S);
  const msg = `NO SENSOR DATA for ${fmt(age, 0)} s — check the sensors and the connection`;
  if (age > STALE_S) {
    if (stale.hidden) announce("No sensor data");
    stale.hidden = false;
    setText("#stale", msg);
  } else {
    stale.hidden = true;
  }
  setText("#dropped", String(state.gaps));
}

// --- events ----------------------------------------------------------------------------------------

const EVENT_TEXT = {
  zero_pose_set: "zero pose set",
  axis_reinitialised: "knee axis re-initialised",
  magnetometers_dropped: "magnetometers ignored: their readings do not turn with the gyroscopes (see the summary)",
  gyroscope_saturated: "a gyroscope reads at its range limit: set a wider range (see the summary)",
  source_lost: "SENSOR SIGNAL LOST",
  source_regained: "sensor signal back",
};

function addEvent(kind, t, detail) {
  const extra = detail && detail.zero_pose_bias_deg !== undefined ? ` (bias ${fmt(detail.zero_pose_bias_deg, 1)}°)` : "";
  const li = el("li", { text: `${t === null || t === undefined ? "" : fmt(t, 1) + " s: "}${EVENT_TEXT[kind] || kind}${extra}` });
  $("#events").prepend(li);
}

// --- live mode --------------------------------------------------------------------------------------

function connect() {
  const ws = new WebSocket(wsUrl(withShare(`/ws/sessions/${SID}`)));
  ws.binaryType = "arraybuffer";
  state.ws = ws;
  ws.onopen = () => ($("#zero").disabled = false);
  ws.onmessage = (ev) => {
    if (ev.data instanceof ArrayBuffer) {
      const dv = new DataView(ev.data);
      const tag = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
      if (tag === "KTA1") onAngles(dv);
      else if (tag === "KTP1") onParticles(dv);
      return;
    }
    const m = JSON.parse(ev.data);
    if (m.type === "status") onStatus(m);
    else if (m.type === "event") {
      addEvent(m.event, m.t, m);
      if (m.event === "source_lost") announce("Sensor signal lost");
    } else if (m.type === "zero_pose") {
      const out = $("#zero-result");
      $("#zero").disabled = false;
      if (m.ok) {
        out.className = "";
        out.textContent = `Zero pose set: bias ${fmt(m.zero_pose_bias_deg, 1)}°`;
        setText("#bias", fmt(m.zero_pose_bias_deg, 1));
      } else {
        out.className = "error";
        out.textContent = `Zero pose not set: ${m.detail}`;
      }
    }
  };
  ws.onclose = (ev) => {
    $("#zero").disabled = true;
    if (state.ws !== ws) return;
    if (ev.code === LINK_ENDED) {
      if (SHARE) linkEnded();
      else toLogin(); // signed out (or the login expired)
      return;
    }
    if (state.live) {
      $("#connection").textContent = ev.code === TOO_SLOW
        ? "connection too slow, reconnecting…"
        : "viewer disconnected, reconnecting…";
      setTimeout(() => state.live && reconnect(), 1000);
    }
  };
}

/** Reconnect; a watcher first checks that the link still works (a refused handshake has no code). */
async function reconnect() {
  if (SHARE) {
    try {
      await api("GET", `/api/sessions/${SID}`); // a 401 ends the link (shareEnded.handler)
    } catch {
      if (state.ended) return;
    }
  }
  if (state.live) connect();
}

/** The share link expired or was revoked: stop everything live and say so. */
function linkEnded() {
  if (state.ended) return;
  state.ended = true;
  state.live = false;
  document.body.dataset.mode = "ended";
  const ws = state.ws;
  state.ws = null;
  if (ws) ws.close();
  const frame = $("#viser");
  frame.removeAttribute("src");
  frame.hidden = true;
  $("#viser-note").textContent = "The 3-D view ended with the share link.";
  $("#viser-note").hidden = false;
  $("#stale").hidden = true;
  $("#share-banner").hidden = true;
  const msg = "This share link has ended (it expired or was revoked): the session is no longer shown. "
    + "Ask the clinician for a new link.";
  $("#share-ended").textContent = msg;
  $("#share-ended").hidden = false;
  $("#connection").textContent = "share link ended";
  $("#age").textContent = "–";
  const b = $("#status");
  b.textContent = "link ended";
  b.className = "badge failed";
  state.status = "link ended";
  announce(msg);
}

function viserSrc() {
  if (!SHARE) return `/viser/${SID}/`;
  // viser's client opens its WebSocket at the page URL without the query (so without ?share=), unless
  // ?websocket= names it: pass the proxy's socket URL with the token there.
  const socket = wsUrl(withShare(`/viser/${SID}`));
  return `${withShare(`/viser/${SID}/`)}&websocket=${encodeURIComponent(socket)}`;
}

function showLive() {
  state.live = true;
  document.body.dataset.mode = "live";
  makeCharts(true);
  $("#j1-chart").hidden = $("#j2-chart").hidden = false;
  $("#zero").hidden = !!SHARE;
  $("#zero").disabled = true;
  $("#stop").hidden = !!SHARE;
  $("#start").hidden = true;
  $("#chart-span").textContent = `(last ${WINDOW_S} s)`;
  const frame = $("#viser");
  frame.hidden = false;
  $("#viser-note").hidden = true;
  if (!frame.src) frame.src = viserSrc();
  connect();
  requestAnimationFrame(render);
  if (!SHARE) loadShareLinks();
}

async function showResults() {
  state.live = false;
  document.body.dataset.mode = "results";
  if (state.ws) {
    const ws = state.ws;
    state.ws = null;
    ws.close();
  }
  $("#stale").hidden = true;
  $("#zero").hidden = true;
  $("#angle-state").hidden = true; // a live state; the results are the whole session's
  $("#angle").classList.remove("unsure");
  $("#stop").hidden = true;
  const frame = $("#viser");
  frame.removeAttribute("src");
  frame.hidden = true;
  $("#viser-note").hidden = false;
  const s = await api("GET", `/api/sessions/${SID}`);
  state.session = s;
  setStatus(s.status);
  $("#start").hidden = !!SHARE || s.status !== "created";
  fillSummary(s);
  if (SHARE) return watchResults(s);
  $("#share").hidden = !SHAREABLE.has(s.status);
  if (s.status === "created") {
    loadShareLinks();
    return;
  }
  const data = await api("GET", `/api/sessions/${SID}/export.json`);
  const rows = data.series.rows;
  const t = rows.map((r) => r[0]);
  const angle = rows.map((r) => r[1]);
  const spread = rows.map((r) => r[2]);
  makeCharts(false);
  $("#j1-chart").hidden = $("#j2-chart").hidden = true;
  charts.angle.setData([t, angle]);
  charts.spread.setData([t, spread]);
  $("#chart-span").textContent = `(whole session, ${fmt(t.length ? t[t.length - 1] - t[0] : 0, 0)} s — drag to zoom)`;
  const last = angle.filter((a) => a !== null).pop();
  setText("#angle", fmt(last, 0));
  $("#events").replaceChildren();
  for (const e of data.events) addEvent(e.kind, e.t, e.detail);
  if (!state.particles) $("#particle-count").textContent = "(shown while live)";
}

/** Watch-only mode after the live part: the summary (no export for a share link), or wait for a start. */
function watchResults(s) {
  if (s.status === "created") {
    $("#connection").textContent = "waiting for the clinician to start the session…";
    setTimeout(async () => {
      if (state.ended) return;
      try {
        const now = await api("GET", `/api/sessions/${SID}`);
        if (now.status === "running") showLive();
        else await showResults();
      } catch (err) {
        if (!state.ended) $("#page-error").textContent = `Could not check the session: ${err.message}`;
      }
    }, 3000);
    return;
  }
  $("#chart-span").textContent = "(the session has ended: its results are with the clinician)";
  $("#share-banner").textContent = `Watching a shared session (read-only): the session has ${s.status}.`;
  if (!state.particles) $("#particle-count").textContent = "(shown while live)";
}

function fillSummary(s) {
  setText("#rom-min", fmt(s.rom_min_deg, 0));
  setText("#rom-max", fmt(s.rom_max_deg, 0));
  setText("#rom-range", fmt(s.rom_range_deg, 0));
  setText("#reps", s.reps === null ? "–" : String(s.reps));
  setText("#bias", fmt(s.zero_pose_bias_deg, 1));
  setText("#spread", fmt(s.axis_spread_deg, 1));
  setText("#samples", String(s.n_samples));
  setText("#rate", s.duration_s ? fmt(s.n_samples / s.duration_s, 0) : "–");
  setText("#age", "–");
  setText("#connection", s.failure_reason ? `failed: ${s.failure_reason}` : s.status);
  const vec = (v) => (v ? `(${v.map((x) => x.toFixed(3)).join(", ")})` : "–");
  $("#axis-final").replaceChildren(
    el("dt", { text: "j1 (thigh)" }),
    el("dd", { text: vec(s.j1) }),
    el("dt", { text: "j2 (shank)" }),
    el("dd", { text: vec(s.j2) }),
    el("dt", { text: "re-initialisations" }),
    el("dd", { text: s.reinitialisations === null ? "–" : String(s.reinitialisations) }),
    el("dt", { text: "duration" }),
    el("dd", { text: s.duration_s ? `${fmt(s.duration_s, 1)} s` : "–" }),
  );
  // the pipeline's notes on the sensors ("magnetometers: ...", "gyro offsets: ..."), one line each
  const notes = (s.sensor_notes || "").split("\n").filter((line) => line);
  if (notes.length) {
    $("#axis-final").append(
      el("dt", { text: "sensor notes" }),
      el("dd", { class: "sensor-notes", "data-testid": "sensor-notes" }, ...notes.map((line) => el("div", { text: line }))),
    );
  }
}

function setStatus(status) {
  if (!status || status === state.status) return;
  state.status = status;
  const b = $("#status");
  b.textContent = status;
  b.className = `badge ${status}`;
}

// --- controls ---------------------------------------------------------------------------------------

$("#zero").addEventListener("click", () => {
  if (!state.ws || state.ws.readyState !== WebSocket.OPEN) return;
  $("#zero").disabled = true;
  $("#zero-result").className = "";
  $("#zero-result").textContent = "Setting the zero pose…";
  state.ws.send(JSON.stringify({ type: "zero_pose" }));
});

$("#stop").addEventListener("click", async () => {
  $("#stop").disabled = true;
  try {
    await api("POST", `/api/sessions/${SID}/stop`);
    await showResults();
  } catch (err) {
    $("#page-error").textContent = `Could not stop: ${err.message}`;
  } finally {
    $("#stop").disabled = false;
  }
});

$("#start").addEventListener("click", async () => {
  $("#start").disabled = true;
  try {
    const s = await api("POST", `/api/sessions/${SID}/start`);
    setStatus(s.status);
    if (s.status === "running") showLive();
    else await showResults();
  } catch (err) {
    $("#page-error").textContent = `Could not start: ${err.message}`;
  } finally {
    $("#start").disabled = false;
  }
});

// --- share links (signed-in clinician) ---------------------------------------------------------------

function shareMsg(text, isError = false) {
  const m = $("#share-msg");
  m.className = isError ? "error" : "";
  m.textContent = text;
}

function linkLabel(link) {
  return link.note ? link.note : `link #${link.id}`;
}

async function loadShareLinks() {
  if (SHARE || $("#share").hidden) return;
  let links;
  try {
    links = await api("GET", `/api/sessions/${SID}/share-links`);
  } catch (err) {
    shareMsg(`Could not list the share links: ${err.message}`, true);
    return;
  }
  const now = Date.now();
  const active = links.filter((l) => l.revoked_at === null && parseTime(l.expires_at) > now);
  $("#share-count").textContent = `(${active.length})`;
  const rows = active.map((l) =>
    el(
      "tr",
      { "data-link-id": String(l.id) },
      el("td", { text: l.note || "–" }),
      el("td", { text: fmtDate(l.created_at) }),
      el("td", { text: fmtDate(l.expires_at) }),
      el(
        "td",
        { class: "actions" },
        el("button", {
          type: "button",
          class: "danger",
          "data-testid": `share-revoke-${l.id}`,
          "aria-label": `Revoke ${linkLabel(l)}, expiring ${fmtDate(l.expires_at)}`,
          text: "Revoke",
          onclick: (ev) => revokeShareLink(l, ev.currentTarget),
        }),
      ),
    ),
  );
  if (!rows.length) rows.push(el("tr", {}, el("td", { colspan: "4", class: "muted", text: "No active links." })));
  $("#share-rows").replaceChildren(...rows);
}

async function revokeShareLink(link, button) {
  button.disabled = true;
  try {
    await api("DELETE", `/api/share-links/${link.id}`);
    shareMsg(`Revoked ${linkLabel(link)}: its watchers are disconnected within seconds.`);
    if ($("#share-new").dataset.linkId === String(link.id)) $("#share-new").hidden = true;
    await loadShareLinks();
    $("#share-create").focus(); // the row (and its button) is gone
  } catch (err) {
    button.disabled = false;
    shareMsg(`Could not revoke ${linkLabel(link)}: ${err.message}`, true);
  }
}

$("#share-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const button = $("#share-create");
  button.disabled = true;
  shareMsg("Creating a link…");
  try {
    const body = { expires_in_s: Number($("#share-expiry").value), note: $("#share-note").value.trim() };
    const link = await api("POST", `/api/sessions/${SID}/share-links`, body);
    // The page shows the expiry to the watcher from the address (display only: the server decides).
    const url = `${location.origin}${link.url}&exp=${Math.floor(parseTime(link.expires_at) / 1000)}`;
    $("#share-url").value = url;
    $("#share-new").dataset.linkId = String(link.id);
    $("#share-new").hidden = false;
    $("#share-note").value = "";
    shareMsg(`Link created for ${linkLabel(link)}, expires ${fmtDate(link.expires_at)}. Copy it now: it is shown only once.`);
    await loadShareLinks();
    $("#share-url").focus();
    $("#share-url").select();
  } catch (err) {
    shareMsg(`Could not create a link: ${err.message}`, true);
  } finally {
    button.disabled = false;
  }
});

$("#share-copy").addEventListener("click", async () => {
  const input = $("#share-url");
  let ok = false;
  try {
    await navigator.clipboard.writeText(input.value);
    ok = true;
  } catch {
    input.focus();
    input.select();
    ok = document.execCommand("copy"); // no clipboard API permission: the old way
  }
  shareMsg(ok ? "Link copied to the clipboard." : "Could not copy: the link is selected, press Ctrl+C.", !ok);
});

// --- watch-only mode (opened with ?share=TOKEN) ---------------------------------------------------------

function applyWatchMode() {
  document.body.dataset.share = "watch";
  for (const sel of ["#export-csv", "#export-json", "#back", "#zero", "#zero-hint", "#zero-result", "#stop", "#start", "#share"]) {
    $(sel).hidden = true;
  }
  $("#controls-h").textContent = "Zero pose (set by the clinician)";
  const exp = Number(new URLSearchParams(location.search).get("exp"));
  const until = Number.isFinite(exp) && exp > 0 ? `link expires at ${fmtDate(exp * 1000)}` : "until the link expires or is revoked";
  $("#share-banner").textContent = `Watching a shared session (read-only), ${until}.`;
  $("#share-banner").hidden = false;
  shareEnded.handler = linkEnded;
}

// --- start-up ---------------------------------------------------------------------------------------

async function main() {
  if (!Number.isInteger(SID)) {
    $("#page-error").textContent = "No session id in the address.";
    return;
  }
  if (SHARE) applyWatchMode();
  setUpLogout();
  $("#export-csv").href = `/api/sessions/${SID}/export.csv`;
  $("#export-csv").setAttribute("download", `session-${SID}.csv`);
  $("#export-json").href = `/api/sessions/${SID}/export.json`;
  $("#export-json").setAttribute("download", `session-${SID}.json`);
  const s = await api("GET", `/api/sessions/${SID}`);
  state.session = s;
  let subject = "";
  if (s.subject_id !== null && !SHARE) {
    try {
      subject = ` · subject ${(await api("GET", `/api/subjects/${s.subject_id}`)).code}`;
    } catch {
      subject = ` · subject #${s.subject_id}`;
    }
  }
  document.title = `KneeTrack · Session ${SID}`;
  $("#title").textContent = `Session #${SID} · ${s.exercise}${subject} · ${fmtDate(s.started_at || s.created_at)}`;
  $("#source-kind").textContent = `(${s.source_kind === "replay" ? "uploaded recording" : s.source_kind})`;
  setStatus(s.status);
  if (!SHARE) for (const e of await api("GET", `/api/sessions/${SID}/events`)) addEvent(e.kind, e.t, e.detail);
  $("#share").hidden = !!SHARE || !SHAREABLE.has(s.status);
  if (s.status === "running") showLive();
  else await showResults();
  setInterval(healthTick, 250);
}

main().catch((err) => {
  if (!state.ended) $("#page-error").textContent = `Could not load session ${SID}: ${err.message}`;
});

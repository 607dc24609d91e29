// stereodist dashboard: one WebSocket (/ws), no library. Messages are
// stereodist.measurement/1 JSON (docs/stream-schema.md); binary frames are JPEG images.
"use strict";

const WINDOW_S = 10;          // plot span
const NO_DATA_MS = 1000;      // no message for this long: the page says so (grey)
const $ = (id) => document.getElementById(id);

// Reason prefixes (docs/live.md) in words for a carer. Unknown reasons are shown as sent.
const WORDS = [
  [/^frozen:left/, () => "left camera image frozen"],
  [/^frozen:right/, () => "right camera image frozen"],
  [/^frozen:pair/, () => "both camera images frozen"],
  [/^stopped:left/, () => "left camera stopped"],
  [/^stopped:right/, () => "right camera stopped"],
  [/^stopped:stream/, () => "cameras stopped"],
  [/^stale/, () => "no new images from the cameras"],
  [/^skew/, () => "cameras out of sync"],
  [/^lost:(.*)/, (m) => `${m[1]} not found`],
  [/^one-view:(\S*)/, (m) => `${m[1]} seen by one camera only`],
  [/^ambiguous:(\S*)/, (m) => `${m[1]} is ambiguous`],
  [/^disparity:(\S*)/, (m) => `${m[1]} outside the working distance`],
  [/^epipolar:(\S*)/, (m) => `cameras misaligned (${m[1]})`],
  [/^recovering/, () => "recovering after a fault"],
  [/^recovered:(\S*)/, (m) => `${m[1]} found again`],
  [/^sigma/, () => "measurement uncertain"],
  [/^drops/, () => "overloaded: frames dropped"],
  [/^filter/, () => "sudden jump: measurement restarted"],
];

function inWords(reason) {
  for (const [re, f] of WORDS) {
    const m = re.exec(reason);
    if (m) return f(m.map((g) => (g === undefined ? g : g.replace(/:$/, ""))));
  }
  return reason;
}

const history = [];           // {t (s, page clock), d, s} ; d/s null when not measured
let lastMessageAt = 0;
let connected = false;

function fmt(v, digits) {
  return v === null || v === undefined || !Number.isFinite(v) ? "—" : v.toFixed(digits);
}

function setBanner(state, reasons) {
  const banner = $("banner");
  banner.dataset.state = state;
  $("state").textContent = state === "NODATA" ? "NO DATA" : state;
  const ul = $("reasons");
  ul.replaceChildren(...reasons.map((r) => {
    const li = document.createElement("li");
    li.textContent = r;
    return li;
  }));
}

function onMeasurement(msg) {
  lastMessageAt = performance.now();
  setBanner(msg.state, (msg.reasons || []).map(inWords));
  const d = msg.distance_mm, s = msg.sigma_mm;
  const el = $("distance");
  el.textContent = fmt(d, 1);
  el.classList.toggle("none", d === null || d === undefined);
  el.dataset.frame = String(msg.frame);
  el.dataset.state = msg.state;
  $("pm").textContent = "± " + (s === null || s === undefined ? "—" : fmt(2 * s, 1));
  const v = msg.closing_speed_mm_s;
  $("speed").textContent = v === null || v === undefined ? "—" : `${fmt(v, 0)} mm/s`;
  const ttc = msg.time_to_contact_s;
  $("ttc").textContent = ttc === null || ttc === undefined ? "—" : `${fmt(ttc, 1)} s`;
  history.push({ t: lastMessageAt / 1000, d: d ?? null, s: s ?? null });
  const cut = lastMessageAt / 1000 - WINDOW_S;
  while (history.length && history[0].t < cut) history.shift();
}

function onHello(h) {
  const v = h.verdict || { level: "unknown", reasons: [] };
  const el = $("verdict");
  el.dataset.level = v.level;
  el.textContent = `calibration: ${v.level}` + (v.reasons.length ? ` — ${v.reasons.join("; ")}` : "");
}

let imageUrl = null;
function onImage(blob) {
  const url = URL.createObjectURL(blob);
  const img = $("image");
  img.onload = () => { if (imageUrl) URL.revokeObjectURL(imageUrl); imageUrl = url; };
  img.src = url;
}

function draw() {
  const c = $("plot");
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr);
    c.height = Math.round(h * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const now = performance.now() / 1000;
  const pts = history.filter((p) => p.d !== null && p.s !== null);
  const left = 44, right = 8, top = 8, bottom = 20;
  const pw = w - left - right, ph = h - top - bottom;
  g.font = "12px system-ui, sans-serif";
  g.fillStyle = "#4b5563";
  g.strokeStyle = "#e5e7eb";
  g.lineWidth = 1;
  for (let k = 0; k <= WINDOW_S; k += 2) {  // time grid, seconds ago
    const x = left + pw * (1 - k / WINDOW_S);
    g.beginPath(); g.moveTo(x, top); g.lineTo(x, top + ph); g.stroke();
    g.textAlign = k === 0 ? "right" : "center";
    g.fillText(k === 0 ? "now" : `-${k}s`, x, h - 5);
  }
  if (!pts.length) return;
  let lo = Infinity, hi = -Infinity;
  for (const p of pts) { lo = Math.min(lo, p.d - 2 * p.s); hi = Math.max(hi, p.d + 2 * p.s); }
  const pad = Math.max((hi - lo) * 0.1, 0.5);
  lo -= pad; hi += pad;
  const X = (t) => left + pw * (1 - (now - t) / WINDOW_S);
  const Y = (v) => top + ph * (1 - (v - lo) / (hi - lo));
  g.textAlign = "left";
  for (const v of [lo + pad, hi - pad]) {
    g.fillText(v.toFixed(1), 2, Y(v) + 4);
    g.beginPath(); g.moveTo(left, Y(v)); g.lineTo(left + pw, Y(v)); g.stroke();
  }
  // runs of consecutive measured points (a gap where the distance was not measured)
  const runs = [];
  let run = [];
  for (const p of history) {
    if (p.d === null || p.s === null) { if (run.length) runs.push(run); run = []; } else run.push(p);
  }
  if (run.length) runs.push(run);
  for (const r of runs) {
    g.fillStyle = "rgba(37, 99, 235, 0.18)";
    g.beginPath();
    r.forEach((p, i) => (i ? g.lineTo(X(p.t), Y(p.d + 2 * p.s)) : g.moveTo(X(p.t), Y(p.d + 2 * p.s))));
    for (let i = r.length - 1; i >= 0; i--) g.lineTo(X(r[i].t), Y(r[i].d - 2 * r[i].s));
    g.closePath(); g.fill();
    g.strokeStyle = "#1d4ed8"; g.lineWidth = 2;
    g.beginPath();
    r.forEach((p, i) => (i ? g.lineTo(X(p.t), Y(p.d)) : g.moveTo(X(p.t), Y(p.d))));
    g.stroke();
  }
}

function tick() {
  if (performance.now() - lastMessageAt > NO_DATA_MS) {
    const why = connected ? "no measurement for over 1 s" : "not connected to stereodist";
    if ($("banner").dataset.state !== "NODATA") setBanner("NODATA", [why]);
    $("distance").textContent = "—";
    $("distance").classList.add("none");
    $("pm").textContent = "± —";
  }
  draw();
  requestAnimationFrame(tick);
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws${location.search}`);
  ws.binaryType = "blob";
  ws.onopen = () => { connected = true; $("link").textContent = "connected"; };
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { onImage(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") onHello(msg);
    else if (msg.schema && msg.schema.startsWith("stereodist.measurement/")) onMeasurement(msg);
  };
  ws.onclose = () => {
    connected = false;
    $("link").textContent = "connection lost, retrying…";
    setTimeout(connect, 1000);
  };
}

connect();
requestAnimationFrame(tick);

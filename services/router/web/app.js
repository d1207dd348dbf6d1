// The operators' live fleet page. One stream (/events, server-sent events
// read with fetch so the bearer token can go in a header) brings a
// snapshot of the gateway's fleet view and then its updates; the page
// keeps that state and redraws at most once a frame. No build step, no
// libraries: this file is served as it is.
"use strict";

const TOKEN_KEY = "grip-token";
const fleet = { name: "", schema: 0, robots: {}, entries: {}, services: {}, clockOffset: 0, window: 60, frames: 0 };
// Where the map's last drawing put the world (for a click), and the goals
// sent from this page, drawn as flags until the robot reaches them.
let mapView = null;
const goalsSent = {};
const GOAL_TOLERANCE_M = 0.5;
let selectedEntry = null;
let redrawQueued = false;

// ---- token: from the address's #token=..., kept for this tab only -------
function takeTokenFromAddress() {
  const token = new URLSearchParams(location.hash.slice(1)).get("token");
  if (token) {
    sessionStorage.setItem(TOKEN_KEY, token);
    history.replaceState(null, "", location.pathname + location.search);
  }
  return Boolean(token);
}
takeTokenFromAddress();
window.addEventListener("hashchange", () => {
  if (takeTokenFromAddress()) { document.getElementById("login").hidden = true; connect(); }
});

function authHeaders() {
  const token = sessionStorage.getItem(TOKEN_KEY);
  return token ? { Authorization: "Bearer " + token } : {};
}

function showLogin(message) {
  document.getElementById("login").hidden = false;
  document.getElementById("login-error").textContent = message || "";
}

document.getElementById("login").addEventListener("submit", (e) => {
  e.preventDefault();
  sessionStorage.setItem(TOKEN_KEY, document.getElementById("token").value.trim());
  document.getElementById("login").hidden = true;
  connect();
});

// ---- the stream ---------------------------------------------------------
function setLink(up, text) {
  const el = document.getElementById("link");
  el.className = "link " + (up ? "up" : "down");
  el.textContent = text;
}

let retryMs = 500;
let connecting = false;

async function connect() {
  if (connecting) return;
  connecting = true;
  try {
    const response = await fetch("events", { headers: { ...authHeaders(), Accept: "text/event-stream" }, cache: "no-store" });
    if (response.status === 401) {
      setLink(false, "token required");
      showLogin(sessionStorage.getItem(TOKEN_KEY) ? "that token was refused" : "");
      return;
    }
    if (!response.ok) throw new Error("HTTP " + response.status);
    setLink(true, "live");
    retryMs = 500;
    await readEvents(response.body.getReader());
    throw new Error("stream ended");
  } catch (err) {
    setLink(false, "reconnecting (" + err.message + ")");
    setTimeout(connect, retryMs);
    retryMs = Math.min(retryMs * 2, 10000);
  } finally {
    connecting = false;
  }
}

async function readEvents(reader) {
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += decoder.decode(value, { stream: true });
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      const data = block.split("\n").filter((l) => l.startsWith("data:")).map((l) => l.slice(5).replace(/^ /, "")).join("\n");
      if (data) apply(JSON.parse(data));
    }
  }
}

// ---- state --------------------------------------------------------------
function mergeTail(list, from, items, max) {
  // `from` numbers items[0] among every item the gateway ever added: skip
  // what we have, and start over after a gap.
  const have = list.from + list.items.length;
  if (from > have) { list.items = []; list.from = from; }
  const skip = Math.max(0, have - from);
  list.items.push(...items.slice(skip));
  if (list.items.length > max) {
    list.from += list.items.length - max;
    list.items.splice(0, list.items.length - max);
  }
}

function apply(frame) {
  fleet.frames += 1;
  fleet.name = frame.fleet;
  if (frame.schema_version) fleet.schema = frame.schema_version;
  fleet.clockOffset = Date.now() / 1000 - frame.now;
  if (frame.kind === "snapshot") { fleet.robots = {}; fleet.entries = {}; fleet.services = {}; }
  for (const [name, r] of Object.entries(frame.robots)) {
    const robot = fleet.robots[name] || (fleet.robots[name] = { trail: { from: 0, items: [] }, history: { from: 0, items: [] } });
    if (frame.kind === "snapshot") { robot.trail = { from: r.trail_from, items: [] }; robot.history = { from: r.history_from, items: [] }; }
    robot.pose = r.pose; robot.estimate = r.estimate; robot.window = r.window; robot.plan = r.plan;
    robot.collisions = r.collisions; robot.collisionsTotal = r.collisions_total;
    mergeTail(robot.trail, r.trail_from, r.trail, 400);
    mergeTail(robot.history, r.history_from, r.history, 300);
    if (r.window) fleet.window = r.window.seconds;
  }
  Object.assign(fleet.entries, frame.entries);
  if (Object.keys(frame.services).length) fleet.services = frame.services;
  if (!redrawQueued) { redrawQueued = true; requestAnimationFrame(() => { redrawQueued = false; render(); }); }
}

// ---- formatting ---------------------------------------------------------
const fmt = (v, digits) => (v === null || v === undefined || !isFinite(v) ? "–" : Number(v).toPrecision(digits));
const serverNow = () => Date.now() / 1000 - fleet.clockOffset;
function age(t) {
  if (!t) return "–";
  const s = Math.max(0, serverNow() - t);
  return s < 90 ? s.toFixed(1) + " s" : s < 5400 ? (s / 60).toFixed(0) + " min" : (s / 3600).toFixed(1) + " h";
}
function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k === "title") e.title = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(c));
  return e;
}

const PALETTE = ["#2f6fdf", "#e0652b", "#2a9d55", "#b43fc2", "#c9a100", "#1aa3b8", "#d43d6a", "#6d5bd0", "#7a8b2c", "#8c5a3c"];
const terrainColours = {};
function terrainColour(name) {
  if (!name) return "#9aa3af";
  if (!terrainColours[name]) terrainColours[name] = PALETTE[(Object.keys(terrainColours).length + 2) % PALETTE.length];
  return terrainColours[name];
}
function robotColour(name) { return PALETTE[Object.keys(fleet.robots).sort().indexOf(name) % PALETTE.length]; }

// ---- rendering ----------------------------------------------------------
function render() {
  document.getElementById("fleet").textContent = fleet.name;
  document.getElementById("window").textContent = fleet.window;
  const names = Object.keys(fleet.robots).sort();
  const planning = names.filter((n) => fleet.robots[n].plan && fleet.robots[n].plan.status === "driving").length;
  const services = Object.values(fleet.services);
  const unwell = services.filter((s) => s.status !== "ok").length;
  document.getElementById("summary").textContent =
    `${names.length} robots, ${planning} driving · ${Object.keys(fleet.entries).length} registry entries · ` +
    `${services.length} services${unwell ? `, ${unwell} not ok` : ""}`;
  for (const n of Object.keys(goalsSent)) {
    const r = fleet.robots[n];
    if (r && r.pose && Math.hypot(r.pose.x - goalsSent[n][0], r.pose.y - goalsSent[n][1]) <= GOAL_TOLERANCE_M) delete goalsSent[n];
  }
  drawMap(names);
  renderGoalChoices(names);
  renderRobots(names);
  renderEntries();
  renderServices();
}

function renderRobots(names) {
  const body = document.querySelector("#robots tbody");
  for (const name of names) {
    const r = fleet.robots[name];
    let row = body.querySelector(`tr[data-robot="${CSS.escape(name)}"]`);
    if (!row) {
      row = el("tr", { "data-robot": name });
      for (const f of ["name", "terrain", "seeded", "alpha", "trace_p", "nis", "gate", "spark", "plan", "seq", "age"]) row.append(el("td", { "data-field": f }));
      row.querySelector('[data-field="spark"]').append(el("canvas", { width: 140, height: 30 }));
      body.append(row);
      [...body.children].sort((a, b) => a.dataset.robot.localeCompare(b.dataset.robot)).forEach((c) => body.append(c));
    }
    const cell = (f) => row.querySelector(`[data-field="${f}"]`);
    const e = r.estimate;
    cell("name").replaceChildren(el("span", { style: `color:${robotColour(name)};font-weight:600` }, name));
    const under = r.pose && r.pose.terrain;
    cell("terrain").replaceChildren(el("span", { style: `color:${terrainColour(under)}` }, under || (e && e.terrain) || "unlabelled"));
    cell("seeded").textContent = e && e.seeded ? `${e.seeded.terrain} r${e.seeded.revision} (${e.seeded.how})` : "alone";
    if (e) {
      cell("alpha").replaceChildren(...e.alpha.map((a, i) =>
        el("span", { class: "alpha" }, el("span", { "data-alpha": i }, fmt(a, 4)), el("span", { class: "pm" }, " ± " + fmt(2 * e.sigma[i], 2)))));
      cell("trace_p").textContent = fmt(e.trace_p, 3);
      cell("seq").textContent = e.seq;
    }
    const w = r.window;
    if (w) {
      cell("nis").textContent = fmt(w.mean_nis, 3);
      const pct = (n) => (w.updates ? Math.round((100 * n) / w.updates) + "%" : "–");
      cell("gate").replaceChildren(
        el("span", { class: "ok" }, pct(w.accepted)), " / ", el("span", { class: w.gated ? "warn" : "" }, pct(w.gated)),
        " / ", el("span", { class: w.regime_change ? "bad" : "" }, String(w.regime_change)), el("span", { class: "muted" }, ` of ${w.updates}`));
    }
    const p = r.plan;
    if (p) {
      const cls = p.status === "driving" ? "ok" : p.status === "reached" ? "muted" : "bad";
      const detail = p.status === "stopped" ? `: ${p.reason}` : ` · ${fmt(p.iteration_ms, 2)} ms${p.fallback ? " · fallback" : ""}`;
      cell("plan").replaceChildren(el("span", { class: cls, title: p.fallback || "" }, p.status + detail));
    } else {
      cell("plan").replaceChildren(el("span", { class: "muted" }, "no plan"));
    }
    cell("age").textContent = age(Math.max(r.pose ? r.pose.received : 0, e ? e.received : 0));
    drawSparkline(cell("spark").firstChild, r.history.items);
  }
}

function drawSparkline(canvas, points) {
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  if (points.length < 2) return;
  const t0 = points[0][0], t1 = points[points.length - 1][0];
  for (const [index, colour] of [[1, "#2f6fdf"], [2, "#e0652b"]]) {
    const values = points.map((p) => p[index]).filter((v) => v !== null && isFinite(v));
    if (!values.length) continue;
    const lo = Math.min(...values), hi = Math.max(...values);
    g.strokeStyle = colour; g.lineWidth = 1.2; g.beginPath();
    let started = false;
    for (const p of points) {
      const v = p[index];
      if (v === null || !isFinite(v)) continue;
      const x = ((p[0] - t0) / Math.max(1, t1 - t0)) * (canvas.width - 2) + 1;
      const y = canvas.height - 2 - ((v - lo) / Math.max(1e-12, hi - lo)) * (canvas.height - 4);
      if (started) g.lineTo(x, y); else { g.moveTo(x, y); started = true; }
    }
    g.stroke();
  }
  const last = points[points.length - 1];
  canvas.title = `trace P ${fmt(last[1], 3)}, mean NIS ${fmt(last[2], 3)} (last ${Math.round(t1 - t0)} s)`;
}

function drawMap(names) {
  const canvas = document.getElementById("map");
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const xs = [], ys = [];
  for (const n of names) {
    const r = fleet.robots[n];
    for (const p of r.trail.items) { xs.push(p[0]); ys.push(p[1]); }
    if (r.pose) { xs.push(r.pose.x); ys.push(r.pose.y); }
    if (r.plan) for (const p of r.plan.nominal) { xs.push(p[0]); ys.push(p[1]); }
  }
  if (!xs.length) {
    g.fillStyle = "#6b7280"; g.font = "14px system-ui"; g.fillText("waiting for odometry…", 20, 30);
    return;
  }
  const pad = 30;
  let [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const span = Math.max(x1 - x0, y1 - y0, 5);
  const scale = Math.min((canvas.width - 2 * pad) / Math.max(x1 - x0, span * 0.2), (canvas.height - 2 * pad) / Math.max(y1 - y0, span * 0.2));
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const X = (x) => canvas.width / 2 + (x - cx) * scale;
  const Y = (y) => canvas.height / 2 - (y - cy) * scale;
  mapView = { cx, cy, scale };
  drawScale(g, canvas, scale);
  const terrains = new Set();
  for (const n of names) {
    const r = fleet.robots[n];
    const trail = r.trail.items;
    g.lineWidth = 3; g.lineCap = "round";
    for (let i = 1; i < trail.length; i++) {
      terrains.add(trail[i][2]);
      g.strokeStyle = terrainColour(trail[i][2]);
      g.beginPath(); g.moveTo(X(trail[i - 1][0]), Y(trail[i - 1][1])); g.lineTo(X(trail[i][0]), Y(trail[i][1])); g.stroke();
    }
    if (r.plan && r.plan.nominal.length > 1) {
      g.setLineDash([4, 3]); g.lineWidth = 1.5; g.strokeStyle = robotColour(n); g.beginPath();
      r.plan.nominal.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]))));
      g.stroke(); g.setLineDash([]);
    }
    g.strokeStyle = "#c62828"; g.lineWidth = 2;
    for (const c of r.collisions || []) {
      const [px, py] = [X(c[0]), Y(c[1])];
      g.beginPath(); g.moveTo(px - 5, py - 5); g.lineTo(px + 5, py + 5); g.moveTo(px + 5, py - 5); g.lineTo(px - 5, py + 5); g.stroke();
    }
    const goal = goalsSent[n];
    if (goal) {
      const [gx, gy] = [X(goal[0]), Y(goal[1])];
      g.strokeStyle = robotColour(n); g.fillStyle = robotColour(n); g.lineWidth = 2;
      g.beginPath(); g.moveTo(gx, gy); g.lineTo(gx, gy - 16); g.stroke();
      g.beginPath(); g.moveTo(gx, gy - 16); g.lineTo(gx + 10, gy - 12); g.lineTo(gx, gy - 8); g.closePath(); g.fill();
    }
    if (r.pose) {
      const [px, py, yaw] = [X(r.pose.x), Y(r.pose.y), r.pose.yaw];
      g.save(); g.translate(px, py); g.rotate(-yaw);
      g.fillStyle = robotColour(n); g.beginPath(); g.moveTo(10, 0); g.lineTo(-6, 6); g.lineTo(-6, -6); g.closePath(); g.fill();
      g.restore();
      g.fillStyle = "#1d2330"; g.font = "12px system-ui"; g.fillText(n, px + 9, py - 9);
    }
  }
  document.getElementById("legend").replaceChildren(...[...terrains].map((t) => el("span", {}, el("i", { style: `background:${terrainColour(t)}` }), t || "unlabelled")));
}

// ---- goals from a click on the map ---------------------------------------
function renderGoalChoices(names) {
  const select = document.getElementById("goal-robot");
  const have = [...select.options].map((o) => o.value).filter(Boolean);
  if (have.join() === names.join()) return;
  const chosen = select.value;
  select.replaceChildren(el("option", { value: "" }, "robot…"), ...names.map((n) => el("option", { value: n }, n)));
  select.value = names.includes(chosen) ? chosen : "";
}

function goalStatus(text, cls) {
  const status = document.getElementById("goal-status");
  status.className = cls || "muted";
  status.textContent = text;
}

document.getElementById("goal-bar").addEventListener("submit", (e) => e.preventDefault());
document.getElementById("map").addEventListener("click", async (e) => {
  const robot = document.getElementById("goal-robot").value;
  if (!robot) { goalStatus("choose a robot first", "warn"); return; }
  if (!mapView || !fleet.schema) { goalStatus("no map yet", "warn"); return; }
  const canvas = e.currentTarget;
  const rect = canvas.getBoundingClientRect();
  // The canvas may be drawn smaller than its pixels: back to its own pixels, then to metres.
  const px = ((e.clientX - rect.left) * canvas.width) / rect.width;
  const py = ((e.clientY - rect.top) * canvas.height) / rect.height;
  const x = Math.round((mapView.cx + (px - canvas.width / 2) / mapView.scale) * 100) / 100;
  const y = Math.round((mapView.cy - (py - canvas.height / 2) / mapView.scale) * 100) / 100;
  const goal = { schema_version: fleet.schema, robot, waypoints: [[x, y]], tolerance: GOAL_TOLERANCE_M };
  goalStatus(`sending (${x}, ${y}) to ${robot}…`);
  try {
    const response = await fetch(`grip/${encodeURIComponent(fleet.name)}/${encodeURIComponent(robot)}/goal`, {
      method: "POST", headers: { ...authHeaders(), "Content-Type": "application/json" }, body: JSON.stringify(goal),
    });
    if (!response.ok) throw new Error(`HTTP ${response.status}: ${await response.text()}`);
    goalsSent[robot] = [x, y];
    goalStatus(`goal (${x}, ${y}) sent to ${robot}`, "ok");
    render();
  } catch (err) {
    goalStatus(`goal not sent: ${err.message}`, "bad");
  }
});

function drawScale(g, canvas, scale) {
  const metres = [1, 2, 5, 10, 20, 50, 100, 200, 500].find((m) => m * scale > 60) || 1000;
  const y = canvas.height - 12;
  g.strokeStyle = "#6b7280"; g.lineWidth = 1; g.beginPath(); g.moveTo(12, y); g.lineTo(12 + metres * scale, y); g.stroke();
  g.fillStyle = "#6b7280"; g.font = "11px system-ui"; g.fillText(`${metres} m`, 16, y - 4);
}

function renderEntries() {
  const body = document.querySelector("#entries tbody");
  const keys = Object.keys(fleet.entries).sort((a, b) => fleet.entries[a].terrain.localeCompare(fleet.entries[b].terrain) || a.localeCompare(b));
  body.replaceChildren(...keys.map((key) => {
    const e = fleet.entries[key];
    const row = el("tr", { "data-entry": key, "data-terrain": e.terrain, class: key === selectedEntry ? "selected" : "" },
      el("td", { style: `color:${terrainColour(e.terrain)};font-weight:600` }, e.terrain), el("td", { title: e.model_id }, e.model_id.slice(0, 8)),
      el("td", { class: "num" }, String(e.version)), el("td", { class: "num" }, String(e.revision)), el("td", { class: "num" }, String(e.contributions)),
      el("td", { class: "wrap" }, e.contributors.join(", ")), el("td", { class: "num", "data-field": "trace_p" }, fmt(e.trace_p, 3)),
      el("td", { class: "num" }, fmt(e.spread, 2)), el("td", {}, age(e.updated) + " ago"));
    row.addEventListener("click", () => showHistory(key, e));
    return row;
  }));
}

async function showHistory(key, entry) {
  selectedEntry = key;
  renderEntries();
  const box = document.getElementById("history");
  box.hidden = false;
  box.replaceChildren(el("p", { class: "muted" }, `loading the history of ${entry.terrain}…`));
  const path = `grip/${fleet.name}/registry/history/${entry.model_id}/${entry.terrain}`;
  try {
    const response = await fetch(path, { headers: authHeaders(), cache: "no-store" });
    if (!response.ok) throw new Error(`HTTP ${response.status}: ${await response.text()}`);
    const records = (await response.json()).map((r) => r.value).filter((v) => v && v.contribution).sort((a, b) => b.received - a.received);
    const rows = records.slice(0, 50).map((r) => {
      const o = r.outcome;
      const cls = o.outcome === "rejected" ? "bad" : o.outcome === "new_version" ? "warn" : "ok";
      return el("tr", {}, el("td", {}, new Date(r.received * 1000).toLocaleTimeString()), el("td", {}, r.contribution.robot),
        el("td", { class: "num" }, String(r.contribution.samples)), el("td", { class: cls }, o.outcome.replace("_", " ")),
        el("td", { class: "wrap" }, o.reason || ""), el("td", { class: "num" }, `v${r.version_after} r${r.revision_after}`));
    });
    box.replaceChildren(el("h2", {}, `History of ${entry.terrain} `, el("small", {}, `(${records.length} contributions, newest first)`)),
      el("table", {}, el("thead", {}, el("tr", {}, ...["received", "robot", "samples", "outcome", "why", "after"].map((h) => el("th", {}, h)))), el("tbody", {}, ...rows)));
  } catch (err) {
    box.replaceChildren(el("p", { class: "bad" }, `history of ${entry.terrain}: ${err.message}`));
  }
}

function renderServices() {
  const body = document.querySelector("#services tbody");
  const keys = Object.keys(fleet.services).sort();
  const short = (obj, digits) => Object.entries(obj || {}).map(([k, v]) => `${k} ${digits ? fmt(v, digits) : v}`).join(", ");
  body.replaceChildren(...keys.map((key) => {
    const s = fleet.services[key];
    const cls = s.status === "ok" ? "ok" : s.status === "degraded" ? "warn" : "bad";
    return el("tr", { "data-service": key }, el("td", {}, s.service), el("td", {}, s.instance),
      el("td", { class: cls, title: s.reason || "" }, s.status + (s.reason ? `: ${s.reason}` : "")),
      el("td", { class: "num" }, age(serverNow() - s.uptime_s)), el("td", { class: "wrap" }, short(s.counters)), el("td", { class: "wrap" }, short(s.gauges, 3)));
  }));
}

setInterval(() => { if (fleet.frames) render(); }, 1000);
connect();

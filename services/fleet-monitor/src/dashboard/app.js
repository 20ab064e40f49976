// The fleet dashboard: the monitor's summary (/api/fleet), then one per period as server-sent
// events (/api/events). Plain DOM, no libraries.
"use strict";

function cell(row, text, cls) {
  const td = document.createElement("td");
  td.textContent = text === undefined || text === null ? "-" : String(text);
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}

function rows(tableId, entries, fill) {
  const body = document.querySelector("#" + tableId + " tbody");
  body.replaceChildren();
  for (const [key, value] of entries) {
    const tr = document.createElement("tr");
    tr.dataset.key = key;
    fill(tr, key, value);
    body.appendChild(tr);
  }
}

function yesNo(row, v) {
  cell(row, v ? "yes" : "no", v ? "yes" : "no");
}

function render(s) {
  document.getElementById("elapsed").textContent = "monitoring for " + Math.round(s.elapsed_s || 0) + " s";
  const now = Date.now();
  rows("robots", Object.entries(s.robots || {}), (tr, id, r) => {
    cell(tr, id);
    yesNo(tr, r.alive);
    cell(tr, r.waypoint);
    cell(tr, r.last_command);
    cell(tr, r.last_seen_ns ? ((now - r.last_seen_ns / 1e6) / 1000).toFixed(1) + " s" : "-");
  });
  rows("services", Object.entries(s.services || {}), (tr, id, v) => {
    cell(tr, id);
    yesNo(tr, v.alive);
    cell(tr, v.received);
    cell(tr, v.published);
    cell(tr, v.rejected, v.rejected > 0 ? "no" : "");
    cell(tr, v.gaps);
    cell(tr, v.duplicates);
  });
  rows("tasks", Object.entries(s.tasks || {}), (tr, id, t) => {
    const o = t.outcome || {};
    cell(tr, id);
    cell(tr, t.target);
    cell(tr, t.scene);
    cell(tr, (t.robots || []).join(" "));
    cell(tr, o.steps !== undefined ? o.steps : t.last_step);
    cell(tr, o.total_cost !== undefined ? o.total_cost.toFixed(1) : "-");
    const outcome = t.state === "ended"
      ? o.reason + (o.reported_location !== null && o.reported_location !== undefined ? " at " + o.reported_location : "")
      : (t.state || "-");
    cell(tr, outcome, "outcome");
    const td = cell(tr, "");
    const bars = document.createElement("span");
    bars.className = "belief";
    for (const p of t.belief || []) {
      const i = document.createElement("i");
      i.style.height = Math.max(1, Math.round(24 * p)) + "px";
      i.title = p.toFixed(3);
      bars.appendChild(i);
    }
    td.appendChild(bars);
  });
  const messages = s.messages || {};
  const rates = s.rates_per_s || {};
  rows("rates", Object.entries(messages), (tr, kind, n) => {
    cell(tr, kind);
    cell(tr, n);
    cell(tr, (rates[kind] || 0).toFixed(2));
  });
  document.getElementById("loss").textContent =
    "lost " + s.lost + ", gaps " + s.gaps + ", duplicates " + s.duplicates;
  const lat = s.latency_ms || {};
  const hist = lat.histogram || [];
  const bounds = lat.buckets_ms || [];
  const max = Math.max(1, ...hist);
  const h = document.getElementById("latency");
  h.replaceChildren();
  hist.forEach((n, i) => {
    const bar = document.createElement("div");
    bar.style.height = Math.round((100 * n) / max) + "%";
    bar.title = n + " in " + (i < bounds.length ? "<= " + bounds[i] + " ms" : "> " + bounds[bounds.length - 1] + " ms");
    const label = document.createElement("span");
    label.textContent = i < bounds.length ? bounds[i] : ">";
    bar.appendChild(label);
    h.appendChild(bar);
  });
  document.getElementById("latency-summary").textContent =
    lat.count + " samples, p50 " + (lat.p50 === null ? "-" : lat.p50.toFixed(1)) +
    " ms, p99 " + (lat.p99 === null ? "-" : lat.p99.toFixed(1)) + " ms";
}

// The map: the floor plan of the current task's scene (/api/map, fetched when the scene
// changes), its waypoints coloured by the task's b', the robots at their waypoints. Drawn as
// inline SVG markup (the bus's x and z on the floor, z up the page).
let map = null;
let mapLoading = null;
let lastSummary = null;

function currentTask(s) {
  const tasks = Object.values(s.tasks || {});
  const running = tasks.filter((t) => t.state !== "ended");
  const pick = running.length ? running : tasks;
  return pick.length ? pick[pick.length - 1] : null;
}

function esc(t) {
  return String(t).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

function loadMap(scene) {
  if (mapLoading === scene) return;
  mapLoading = scene;
  fetch("/api/map").then((r) => r.json()).then((m) => {
    if (m && m.scene) map = m;
  }).finally(() => {
    mapLoading = null;
    if (lastSummary && map && map.scene === scene) drawMap(lastSummary);
  });
}

function beliefColor(p) {
  const t = Math.sqrt(Math.min(1, Math.max(0, p)));
  const c = (a, b) => Math.round(255 * (a + (b - a) * t));
  return "rgb(" + c(0.15, 1.0) + "," + c(0.2, 0.9) + "," + c(0.55, 0.1) + ")";
}

function drawMap(s) {
  const el = document.getElementById("map");
  const task = currentTask(s);
  document.getElementById("map-scene").textContent = task ? task.scene : "";
  if (task && (!map || map.scene !== task.scene)) loadMap(task.scene);
  if (!task || !map || map.scene !== task.scene) {
    el.innerHTML = '<p class="empty">' + (task ? "loading the map of " + esc(task.scene) : "no task yet") + "</p>";
    return;
  }
  const c = map.cell_size_m || 0.25;
  const pts = map.cells.concat(map.waypoints);
  const xs = pts.map((p) => p[0]);
  const zs = pts.map((p) => p[1]);
  const minX = Math.min(...xs) - c, maxX = Math.max(...xs) + c;
  const minZ = Math.min(...zs) - c, maxZ = Math.max(...zs) + c;
  const f = (v) => v.toFixed(3);
  const parts = ['<svg id="map-svg" viewBox="' + f(minX) + " " + f(-maxZ) + " " + f(maxX - minX) + " " + f(maxZ - minZ) + '" preserveAspectRatio="xMidYMid meet">'];
  for (const [x, z] of map.cells) {
    parts.push('<rect class="cell" x="' + f(x - c / 2) + '" y="' + f(-z - c / 2) + '" width="' + f(c) + '" height="' + f(c) + '"/>');
  }
  for (const r of map.receptacles) {
    parts.push('<rect class="receptacle" x="' + f(r.at[0] - 0.1) + '" y="' + f(-r.at[1] - 0.1) + '" width="0.2" height="0.2"><title>' + esc(r.type) + "</title></rect>");
  }
  for (const [i, j] of map.edges) {
    const a = map.waypoints[i], b = map.waypoints[j];
    if (!a || !b) continue;
    parts.push('<line class="edge" x1="' + f(a[0]) + '" y1="' + f(-a[1]) + '" x2="' + f(b[0]) + '" y2="' + f(-b[1]) + '"/>');
  }
  const belief = task.belief || [];
  const radius = [];
  map.waypoints.forEach(([x, z], i) => {
    const p = belief.length === map.waypoints.length ? belief[i] : 0;
    const r = 0.06 + 0.3 * Math.sqrt(Math.max(0, p));
    radius[i] = r;
    parts.push('<circle class="waypoint" data-waypoint="' + i + '" cx="' + f(x) + '" cy="' + f(-z) + '" r="' + f(r) + '" fill="' + beliefColor(p) + '"><title>w' + i + ": b' " + p.toFixed(3) + "</title></circle>");
    parts.push('<text x="' + f(x) + '" y="' + f(-z + r + 0.16) + '">w' + i + "</text>");
  });
  const here = {};
  for (const id of task.robots || []) {
    const r = (s.robots || {})[id];
    if (!r || r.waypoint === null || r.waypoint === undefined) continue;
    const w = map.waypoints[r.waypoint];
    if (!w) continue;
    const k = here[r.waypoint] = (here[r.waypoint] || 0) + 1;
    // Above its waypoint's circle (whose size is the belief there), robots side by side.
    const x = w[0] + 0.22 * (k - 1), z = -w[1] - radius[r.waypoint] - 0.12;
    parts.push('<g class="robot" data-robot="' + esc(id) + '"><path d="M' + f(x) + " " + f(z - 0.12) + " l0.1 0.2 l-0.2 0 z\"/><text x=\"" + f(x) + '" y="' + f(z - 0.16) + '">' + esc(id) + "</text></g>");
  }
  parts.push("</svg>");
  el.innerHTML = parts.join("");
}

function connect() {
  const state = document.getElementById("connection");
  const events = new EventSource("/api/events");
  events.onopen = () => { state.textContent = "live"; state.className = "state live"; };
  events.onmessage = (e) => show(JSON.parse(e.data));
  events.onerror = () => { state.textContent = "reconnecting"; state.className = "state"; };
}

function show(s) {
  lastSummary = s;
  render(s);
  drawMap(s);
}

// `/?once`: one snapshot, no live stream (for printing and headless browsers, whose virtual
// time never runs out while a stream is open).
const live = !new URLSearchParams(location.search).has("once");
fetch("/api/fleet").then((r) => r.json()).then(show).then(() => {
  if (!live) {
    const state = document.getElementById("connection");
    state.textContent = "snapshot at " + new Date().toLocaleTimeString();
    state.className = "state";
  }
}, () => {
  document.getElementById("connection").textContent = "cannot read /api/fleet";
}).finally(() => { if (live) connect(); });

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

function connect() {
  const state = document.getElementById("connection");
  const events = new EventSource("/api/events");
  events.onopen = () => { state.textContent = "live"; state.className = "state live"; };
  events.onmessage = (e) => render(JSON.parse(e.data));
  events.onerror = () => { state.textContent = "reconnecting"; state.className = "state"; };
}

fetch("/api/fleet").then((r) => r.json()).then(render).finally(connect);

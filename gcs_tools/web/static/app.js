// heli-gcs web: draws the frames of gcs_tools.web.fleet_view (docs/web.md) by hand in SVG.
// Live: server-sent events from /api/stream. Replay: /api/frame?t=S, driven by play/pause and a slider.
// window.heliformView exposes what the page shows (frames received, the measured rate, the last frame).
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
const MAP_SIZE = 600;
const TRAIL_S = 15;

const view = {
  info: null,
  last: null,
  frames: 0,
  rateHz: 0,
  arrivals: [],
  series: {},          // id -> [[t, error], ...]: live, appended per frame; replay, the whole run
  trails: {},          // id -> [[t, north, east], ...]
  extent: null,        // the map's window: {cn, ce, span} in metres
  serverLost: false,
  replay: {playing: false, t: 0, start: 0, end: 0, inflight: false, pending: null, timer: null},
};
window.heliformView = view;

const $ = (id) => document.getElementById(id);
const colour = (id) => COLOURS[(Number(id) - 1 + COLOURS.length) % COLOURS.length];
const fmt = (x, digits = 1) => (x === null || x === undefined || !Number.isFinite(x) ? "–" : x.toFixed(digits));
const esc = (text) => String(text).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));

function niceStep(span, count) {
  const raw = span / Math.max(count, 1);
  const power = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) {
    if (m * power >= raw) return m * power;
  }
  return 10 * power;
}

function niceCeil(x) {
  if (!(x > 0)) return 1;
  const power = Math.pow(10, Math.floor(Math.log10(x)));
  for (const m of [1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10]) {
    if (m * power >= x) return m * power;
  }
  return 10 * power;
}

// -- frames arrive ------------------------------------------------------------------------------
function receive(frame, live) {
  view.last = frame;
  view.frames += 1;
  const now = performance.now();
  view.arrivals.push(now);
  while (view.arrivals.length > 2 && now - view.arrivals[0] > 3000) view.arrivals.shift();
  const span = (view.arrivals[view.arrivals.length - 1] - view.arrivals[0]) / 1000;
  view.rateHz = span >= 1 ? (view.arrivals.length - 1) / span : 0;  // measured over 1 to 3 s
  if (live) {
    for (const v of frame.vehicles) {
      if (v.formation_error_m === null || v.lost) continue;
      (view.series[v.id] = view.series[v.id] || []).push([frame.t_s, v.formation_error_m]);
    }
    for (const points of Object.values(view.series)) {
      while (points.length && points[0][0] < frame.t_s - 60) points.shift();
    }
  }
  for (const v of frame.vehicles) {
    if (!v.position_ned_m) continue;
    const trail = (view.trails[v.id] = view.trails[v.id] || []);
    const p = v.position_ned_m;
    const tail = trail[trail.length - 1];
    if (!tail || tail[1] !== p[0] || tail[2] !== p[1]) trail.push([frame.t_s, p[0], p[1]]);
    while (trail.length && trail[0][0] < frame.t_s - TRAIL_S) trail.shift();
  }
  render(frame);
}

function render(frame) {
  $("source").textContent = frame.source;
  $("rate").textContent = `${view.rateHz ? fmt(view.rateHz, 1) : "–"} frames/s`;
  $("clock").textContent = frame.link_time_s === null ? "t = –" : `t = ${fmt(frame.link_time_s, 1)} s`;
  const c = frame.counts;
  $("counts").textContent = `${c.followers} vehicles · ${c.armed} armed · ${c.lost} lost`;
  showBanner();
  drawMap(frame);
  drawAltitude(frame);
  drawTable(frame);
  drawFenceText(frame);
  drawChart(frame);
}

function showBanner() {
  const banner = $("banner");
  if (view.serverLost) {
    banner.textContent = "Connection to heli-gcs web lost: retrying… (is heli-gcs web still running?)";
    banner.className = "server";
    banner.hidden = false;
  } else if (view.last && view.last.message) {
    banner.textContent = view.last.message;
    banner.className = "";
    banner.hidden = false;
  } else {
    banner.hidden = true;
  }
}

// -- the map --------------------------------------------------------------------------------------
function fitExtent(points) {
  if (!points.length) points = [[0, 0]];
  const ns = points.map((p) => p[0]);
  const es = points.map((p) => p[1]);
  const [n0, n1, e0, e1] = [Math.min(...ns), Math.max(...ns), Math.min(...es), Math.max(...es)];
  const needed = Math.max(n1 - n0, e1 - e0, 16) * 1.3 + 4;
  const old = view.extent;
  const inside = old && points.every((p) => Math.abs(p[0] - old.cn) < old.span * 0.45 && Math.abs(p[1] - old.ce) < old.span * 0.45);
  if (old && inside && needed > old.span / 3) return old;  // hysteresis: no re-scaling for small moves
  const span = niceCeil(needed);
  view.extent = {cn: (n0 + n1) / 2, ce: (e0 + e1) / 2, span};
  return view.extent;
}

function svg(tag, attrs, text) {
  const el = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

function drawMap(frame) {
  const map = $("map");
  const points = [];
  const leaderPos = frame.leader && frame.leader.position_ned_m;
  for (const v of frame.vehicles) {
    if (v.position_ned_m) points.push(v.position_ned_m);
    if (v.slot_position_ned_m) points.push(v.slot_position_ned_m);
  }
  if (leaderPos) points.push(leaderPos);
  const ext = fitExtent(points);
  const k = MAP_SIZE / ext.span;
  const px = (n, e) => [(e - ext.ce) * k + MAP_SIZE / 2, -(n - ext.cn) * k + MAP_SIZE / 2];
  const parts = [];
  // grid every nice step, labelled in metres from home
  const step = niceStep(ext.span, 8);
  const grid = svg("g", {class: "grid"});
  for (let e = Math.ceil((ext.ce - ext.span / 2) / step) * step; e <= ext.ce + ext.span / 2; e += step) {
    const [x] = px(0, e);
    grid.append(svg("line", {x1: x, y1: 0, x2: x, y2: MAP_SIZE}));
    grid.append(svg("text", {x: x + 2, y: MAP_SIZE - 4}, `E ${+e.toFixed(1)}`));
  }
  for (let n = Math.ceil((ext.cn - ext.span / 2) / step) * step; n <= ext.cn + ext.span / 2; n += step) {
    const [, y] = px(n, 0);
    grid.append(svg("line", {x1: 0, y1: y, x2: MAP_SIZE, y2: y}));
    grid.append(svg("text", {x: 3, y: y - 3}, `N ${+n.toFixed(1)}`));
  }
  parts.push(grid);
  const [hx, hy] = px(0, 0);
  // the horizontal fence: GF_MAX_HOR_DIST around home, one circle per radius heard (vehicles may differ)
  for (const [radius, group] of fenceRadii(frame)) {
    const breach = group.some((v) => v.fence_status === "breach");
    parts.push(svg("circle", {class: "fence" + (breach ? " breach" : ""), cx: hx.toFixed(1), cy: hy.toFixed(1),
      r: (radius * k).toFixed(2), "data-radius-m": radius, "data-ids": group.map((v) => v.id).join(",")}));
  }
  const home = svg("g", {class: "home"});
  home.append(svg("line", {x1: hx - 6, y1: hy, x2: hx + 6, y2: hy}), svg("line", {x1: hx, y1: hy - 6, x2: hx, y2: hy + 6}));
  parts.push(home);
  parts.push(svg("text", {x: MAP_SIZE - 22, y: 18, class: "axis", fill: "#6b7480", "font-size": 13}, "N ↑"));
  // trails, slots, vehicles, leader
  for (const v of frame.vehicles) {
    const trail = view.trails[v.id];
    if (trail && trail.length > 1) {
      parts.push(svg("polyline", {class: "trail", stroke: v.lost ? "#a3a9b1" : colour(v.id),
        points: trail.map((p) => px(p[1], p[2]).map((q) => q.toFixed(1)).join(",")).join(" ")}));
    }
  }
  for (const v of frame.vehicles) {
    if (!v.slot_position_ned_m) continue;
    const [sx, sy] = px(v.slot_position_ned_m[0], v.slot_position_ned_m[1]);
    const c = v.lost ? "#a3a9b1" : colour(v.id);
    if (v.position_ned_m) {
      const [x, y] = px(v.position_ned_m[0], v.position_ned_m[1]);
      parts.push(svg("line", {class: "slot-link", x1: x, y1: y, x2: sx, y2: sy, stroke: c}));
    }
    parts.push(svg("circle", {class: "slot", cx: sx, cy: sy, r: 7, stroke: c, "data-id": v.id}));
  }
  if (frame.leader && leaderPos) {
    const [x, y] = px(leaderPos[0], leaderPos[1]);
    const g = svg("g", {class: "leader" + (frame.leader.lost ? " lost" : ""), transform: `translate(${x.toFixed(1)},${y.toFixed(1)})`,
      "data-id": frame.leader.id, "data-north": leaderPos[0], "data-east": leaderPos[1], "data-lost": frame.leader.lost});
    g.append(svg("rect", {x: -6, y: -6, width: 12, height: 12, transform: "rotate(45)"}));
    g.append(svg("text", {x: 10, y: 16}, frame.leader.lost ? `L${frame.leader.id} LOST` : `L${frame.leader.id}`));
    parts.push(g);
  }
  for (const v of frame.vehicles) {
    if (!v.position_ned_m) continue;
    const p = v.position_ned_m;
    const [x, y] = px(p[0], p[1]);
    const g = svg("g", {class: "vehicle" + (v.lost ? " lost" : ""), transform: `translate(${x.toFixed(1)},${y.toFixed(1)})`,
      "data-id": v.id, "data-north": p[0], "data-east": p[1], "data-alt": -p[2], "data-mode": v.mode,
      "data-lost": v.lost, "data-heading": v.heading_deg === null ? "" : v.heading_deg});
    g.setAttribute("data-fence", v.fence_status);
    if (v.fence_status === "breach" || v.fence_status === "near") {
      g.append(svg("circle", {class: `fence-ring ${v.fence_status}`, r: 15}));
    }
    if (v.heading_deg === null) {
      g.append(svg("circle", {class: "body", r: 7, fill: colour(v.id)}));
    } else {
      g.append(svg("polygon", {points: "0,-12 8,9 0,4 -8,9", fill: colour(v.id), transform: `rotate(${v.heading_deg})`}));
    }
    g.append(svg("text", {x: 11, y: -8, fill: colour(v.id)}, v.lost ? `${v.id} LOST` : `${v.id} ${v.mode}`));
    parts.push(g);
  }
  map.replaceChildren(...parts);
}

// -- the fence ------------------------------------------------------------------------------------
// radius (m) -> the vehicles (followers and leader) whose GF_MAX_HOR_DIST it is
function fenceRadii(frame) {
  const radii = new Map();
  for (const v of [...frame.vehicles, ...(frame.leader ? [frame.leader] : [])]) {
    const r = v.fence && v.fence.max_hor_dist_m;
    if (r === null || r === undefined) continue;
    if (!radii.has(r)) radii.set(r, []);
    radii.get(r).push(v);
  }
  return radii;
}

const nodeLabel = (v) => (v.kind === "leader" ? `L${v.id}` : `${v.id}`);
const metres = (x) => (x === null ? "?" : `${+x.toFixed(1)} m`);

function fenceWords(f) {
  if (!f) return "unknown (no GF_* parameter heard)";
  const words = [`${metres(f.max_hor_dist_m)} from home`, `floor ${metres(f.alt_min_m)}`, `ceiling ${metres(f.alt_max_m)}`];
  if (f.min_sep_m !== undefined && f.min_sep_m !== null) words.push(`separation ${metres(f.min_sep_m)}`);
  if (f.action) words.push(`on breach ${f.action}`);
  return words.join(" · ");
}

// one line per fence: "vehicles 1, 2: 30 m from home · floor 1 m · ceiling 120 m · ..."
function drawFenceText(frame) {
  const lines = new Map();
  for (const v of [...frame.vehicles, ...(frame.leader ? [frame.leader] : [])]) {
    const text = fenceWords(v.fence);
    if (!lines.has(text)) lines.set(text, []);
    lines.get(text).push(nodeLabel(v));
  }
  const rows = [...lines].map(([text, ids]) => `<div>${ids.length > 1 ? "vehicles" : "vehicle"} ${esc(ids.join(", "))}: ${esc(text)}</div>`);
  const out = frame.vehicles.filter((v) => v.fence_status === "breach" || v.fence_status === "near")
    .map((v) => `<div class="fence-${v.fence_status}">${v.id} ${v.fence_status === "breach" ? "OUTSIDE" : "near"}: ${esc(v.fence_reason)}</div>`);
  $("fence").innerHTML = rows.length ? rows.concat(out).join("") : "no vehicle heard";
}

// -- the altitude strip ---------------------------------------------------------------------------
function drawAltitude(frame) {
  const el = $("altitude");
  const H = 600, top = 14, bottom = 586;
  const alts = frame.vehicles.filter((v) => v.position_ned_m).map((v) => -v.position_ned_m[2]);
  for (const v of frame.vehicles) if (v.slot_position_ned_m) alts.push(-v.slot_position_ned_m[2]);
  if (frame.leader && frame.leader.position_ned_m) alts.push(-frame.leader.position_ned_m[2]);
  const max = niceCeil(Math.max(10, ...alts) * 1.15);
  const min = Math.min(0, ...alts);
  const y = (a) => bottom - ((a - min) / (max - min)) * (bottom - top);
  const parts = [];
  const axis = svg("g", {class: "axis"});
  axis.append(svg("line", {x1: 34, y1: top, x2: 34, y2: bottom}));
  const step = niceStep(max - min, 8);
  for (let a = Math.ceil(min / step) * step; a <= max + 1e-9; a += step) {
    axis.append(svg("line", {x1: 30, y1: y(a), x2: 34, y2: y(a)}));
    axis.append(svg("text", {x: 2, y: y(a) + 4}, `${+a.toFixed(1)}`));
  }
  parts.push(axis);
  // the followers' floors and ceilings heard (GF_ALT_MIN, GF_ALT_MAX): a line where the strip reaches, else a note
  const limits = new Map();
  for (const v of frame.vehicles) {
    if (!v.fence) continue;
    for (const [kind, alt] of [["floor", v.fence.alt_min_m], ["ceiling", v.fence.alt_max_m]]) {
      if (alt !== null) limits.set(`${kind} ${alt}`, [kind, alt]);
    }
  }
  let above = 0;
  for (const [kind, alt] of limits.values()) {
    if (alt <= max) {
      parts.push(svg("line", {class: `fence-${kind}`, x1: 34, y1: y(alt).toFixed(1), x2: 140, y2: y(alt).toFixed(1), "data-alt-m": alt}));
      parts.push(svg("text", {class: "fence-label", x: 138, y: y(alt) - 3, "text-anchor": "end"}, `${kind} ${+alt.toFixed(1)}`));
    } else {
      parts.push(svg("text", {class: "fence-label", x: 138, y: top + 10 + 12 * above++, "text-anchor": "end",
        "data-alt-m": alt}, `${kind} ${+alt.toFixed(1)} ↑`));
    }
  }
  if (frame.leader && frame.leader.position_ned_m) {
    const ly = y(-frame.leader.position_ned_m[2]);
    parts.push(svg("line", {class: "leader-line", x1: 34, y1: ly, x2: 140, y2: ly}));
    parts.push(svg("text", {x: 108, y: ly - 4, "font-size": 11, fill: "#243447"}, "L"));
  }
  frame.vehicles.forEach((v, i) => {
    if (!v.position_ned_m) return;
    const a = -v.position_ned_m[2];
    const x = 48 + (i % 5) * 18;
    if (v.slot_position_ned_m) {  // where its slot is, for the altitude
      parts.push(svg("circle", {class: "alt-slot", cx: x, cy: y(-v.slot_position_ned_m[2]), r: 4,
        stroke: v.lost ? "#a3a9b1" : colour(v.id)}));
    }
    const g = svg("g", {class: "alt-marker" + (v.lost ? " lost" : ""), "data-id": v.id, "data-alt": a,
      transform: `translate(${x},${y(a).toFixed(1)})`});
    g.append(svg("polygon", {points: "-6,0 6,0 0,-9", fill: colour(v.id)}));
    g.append(svg("text", {x: -4, y: 14, fill: v.lost ? "#7c838b" : colour(v.id)}, `${v.id}`));
    parts.push(g);
  });
  el.replaceChildren(...parts);
  el.setAttribute("viewBox", `0 0 140 ${H}`);
}

// -- the table ------------------------------------------------------------------------------------
// link health: LOST with the time since anything was heard; else the heartbeat's age
function linkText(v) {
  if (v.lost) {
    const silent = v.last_message_age_s === null || v.last_message_age_s === undefined ? v.heartbeat_age_s : v.last_message_age_s;
    return `LOST ${fmt(silent, 1)} s`;
  }
  return v.heartbeat_age_s === null ? "ok" : `ok ${fmt(v.heartbeat_age_s, 1)} s`;
}

const FENCE_TEXT = {inside: "in", near: "near", breach: "OUT", unknown: "?"};

function drawTable(frame) {
  const rows = frame.vehicles.map((v) => {
    // neighbour_age_max_ms: the oldest newest state of any sender in force (65535: never heard)
    const age = v.neighbour_age_max_ms;
    const stale = age !== null && age > 1000;
    const nb = v.neighbours === null ? "–" : `${v.neighbours}` + (age === null ? "" : stale ? " stale" : ` · ${age} ms`);
    const alt = v.position_ned_m ? -v.position_ned_m[2] : null;
    return `<tr class="${v.lost ? "lost" : ""}" data-id="${v.id}">` +
      `<td><span class="swatch" style="background:${v.lost ? "#a3a9b1" : colour(v.id)}"></span>${v.id}</td>` +
      `<td class="mode">${esc(v.mode)}</td><td>${v.armed ? "yes" : "no"}</td>` +
      `<td class="link">${linkText(v)}</td><td class="num ${stale ? "stale" : ""}">${nb}</td>` +
      `<td class="num">${fmt(v.formation_error_m, 3)}</td><td class="num">${fmt(alt, 2)}</td>` +
      `<td class="fence-${v.fence_status}" title="${esc(v.fence_reason || "")}">${FENCE_TEXT[v.fence_status]}</td></tr>`;
  });
  if (frame.leader) {
    const l = frame.leader;
    const alt = l.position_ned_m ? -l.position_ned_m[2] : null;
    rows.push(`<tr class="${l.lost ? "lost" : ""}" data-id="${l.id}"><td>L${l.id}</td><td>${esc(l.mode)}</td><td></td>` +
      `<td class="link">${linkText(l)}</td><td></td><td></td><td class="num">${fmt(alt, 2)}</td>` +
      `<td class="fence-${l.fence_status}" title="${esc(l.fence_reason || "")}">${FENCE_TEXT[l.fence_status]}</td></tr>`);
  }
  if (!rows.length) rows.push(`<tr><td colspan="8" class="muted">no vehicle heard</td></tr>`);
  document.querySelector("#vehicles tbody").innerHTML = rows.join("");
}

// -- the formation-error chart ----------------------------------------------------------------------
function drawChart(frame) {
  const el = $("chart");
  const W = 900, H = 220, left = 48, right = 70, top = 10, bottom = 190;
  const t1 = frame.t_s, t0 = t1 - 60;
  const windowed = {};
  let max = 0;
  for (const [id, points] of Object.entries(view.series)) {
    const sel = points.filter((p) => p[0] >= t0 && p[0] <= t1);
    windowed[id] = sel;
    for (const p of sel) max = Math.max(max, p[1]);
  }
  max = niceCeil(Math.max(max * 1.1, 0.05));
  const x = (t) => left + ((t - t0) / 60) * (W - left - right);
  const y = (e) => bottom - (e / max) * (bottom - top);
  const parts = [];
  const axis = svg("g", {class: "axis"});
  axis.append(svg("path", {d: `M${left},${top} V${bottom} H${W - right}`}));
  const step = niceStep(max, 4);
  for (let e = 0; e <= max + 1e-9; e += step) {
    axis.append(svg("line", {x1: left - 4, y1: y(e), x2: W - right, y2: y(e), stroke: "#eef0f2"}));
    axis.append(svg("text", {x: 2, y: y(e) + 4}, `${+e.toFixed(3)}`));
  }
  for (let s = 0; s <= 60; s += 10) {
    axis.append(svg("text", {x: x(t1 - s) - 10, y: bottom + 16}, s === 0 ? "now" : `-${s} s`));
  }
  parts.push(axis);
  const lost = new Set(frame.vehicles.filter((v) => v.lost).map((v) => String(v.id)));
  let row = 0;
  for (const [id, sel] of Object.entries(windowed)) {
    if (sel.length > 1) {
      parts.push(svg("polyline", {class: "series", stroke: lost.has(id) ? "#a3a9b1" : colour(id), "data-id": id,
        points: sel.map((p) => `${x(p[0]).toFixed(1)},${y(p[1]).toFixed(1)}`).join(" ")}));
    }
    parts.push(svg("text", {x: W - right + 8, y: top + 14 + 16 * row, fill: colour(id), "font-size": 12}, `vehicle ${id}`));
    row += 1;
  }
  el.replaceChildren(...parts);
}

// -- live -----------------------------------------------------------------------------------------
function startLive(info) {
  $("mode-title").textContent = "live";
  if (info.commands.length) $("commands").hidden = false;
  const stream = new EventSource("/api/stream");
  stream.addEventListener("history", (e) => {
    const data = JSON.parse(e.data);
    view.series = data.series;
  });
  stream.addEventListener("frame", (e) => {
    view.serverLost = false;
    receive(JSON.parse(e.data), true);
  });
  stream.onerror = () => {
    view.serverLost = true;
    showBanner();
  };
  for (const button of document.querySelectorAll("#commands button")) {
    button.addEventListener("click", () => confirmCommand(button.dataset.command));
  }
}

const COMMAND_TEXT = {
  hold: (n) => `Switch every follower heard (${n}) to HOLD? Each stops and holds where it is.`,
  land: (n) => `Land every follower heard (${n}) where it is? Each descends and disarms on touchdown.`,
};

function confirmCommand(name) {
  const n = view.last ? view.last.vehicles.length : 0;
  const dialog = $("confirm");
  $("confirm-text").textContent = COMMAND_TEXT[name](n);
  $("confirm-ok").textContent = name === "land" ? "Land all" : "Hold all";
  dialog.returnValue = "";
  dialog.onclose = () => {
    if (dialog.returnValue === "ok") sendCommand(name);
    else $("command-result").textContent = `${name}: cancelled, nothing sent`;
  };
  dialog.showModal();
}

async function sendCommand(name) {
  const buttons = document.querySelectorAll("#commands button");
  buttons.forEach((b) => (b.disabled = true));
  $("command-result").textContent = `${name}: sending…`;
  try {
    const response = await fetch(`/api/command/${name}`, {method: "POST", headers: {"X-Heliform-Confirm": name}});
    const body = await response.json();
    if (!response.ok) {
      $("command-result").textContent = `${name}: ${body.error || response.status}`;
    } else {
      const lines = body.answers.map((a) => a.text);
      $("command-result").textContent = `${name}: ${body.ok ? "accepted by all" : "not accepted by all"}\n${lines.join("\n")}`;
    }
  } catch (err) {
    $("command-result").textContent = `${name}: no answer from heli-gcs web (${err})`;
  } finally {
    buttons.forEach((b) => (b.disabled = false));
  }
}

// -- replay ---------------------------------------------------------------------------------------
async function startReplay(info) {
  const r = view.replay;
  r.start = info.replay.t_start_s;
  r.end = info.replay.t_end_s;
  r.t = r.start;
  $("mode-title").textContent = "replay";
  $("replay-bar").hidden = false;
  const slider = $("time-slider");
  slider.min = r.start;
  slider.max = r.end;
  slider.value = r.start;
  const errors = await (await fetch("/api/errors")).json();
  view.series = errors.series;
  slider.addEventListener("input", () => {
    view.trails = {};
    seek(Number(slider.value));
  });
  $("play-button").addEventListener("click", () => (r.playing ? pause() : play()));
  seek(r.start);
}

function play() {
  const r = view.replay;
  if (r.t >= r.end) seek(r.start);
  r.playing = true;
  $("play-button").textContent = "Pause";
  let previous = performance.now();
  r.timer = setInterval(() => {
    const now = performance.now();
    const t = Math.min(r.end, r.t + ((now - previous) / 1000) * Number($("speed").value));
    previous = now;
    seek(t);
    if (t >= r.end) pause();
  }, 100);
}

function pause() {
  const r = view.replay;
  r.playing = false;
  clearInterval(r.timer);
  $("play-button").textContent = "Play";
}

function seek(t) {
  const r = view.replay;
  r.t = t;
  $("time-slider").value = t;
  $("replay-time").textContent = `t = ${fmt(t, 1)} / ${fmt(r.end, 1)} s`;
  if (r.inflight) {
    r.pending = t;
    return;
  }
  r.inflight = true;
  fetch(`/api/frame?t=${t}`)
    .then((response) => response.json())
    .then((frame) => receive(frame, false))
    .catch(() => {
      view.serverLost = true;
      showBanner();
    })
    .finally(() => {
      r.inflight = false;
      if (r.pending !== null) {
        const next = r.pending;
        r.pending = null;
        seek(next);
      }
    });
}

// -- start --------------------------------------------------------------------------------------------
async function main() {
  try {
    const info = await (await fetch("/api/info")).json();
    view.info = info;
    if (info.mode === "replay") await startReplay(info);
    else startLive(info);
  } catch (err) {
    view.serverLost = true;
    showBanner();
  }
}

main();

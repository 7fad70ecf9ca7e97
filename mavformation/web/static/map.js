"use strict";
// The map page: draws frames (docs/map.md) on a canvas, east/north in metres, and lists the
// vehicles in a table. Live: frames over a WebSocket. Replay: every frame at once, a slider.
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
                 "#bcbd22", "#7f7f7f"];
const TRAIL_S = 30;        // seconds of mission time behind each vehicle (about one orbit at 0.2 rad/s)
const canvas = document.getElementById("map");
const ctx = canvas.getContext("2d");
const $ = id => document.getElementById(id);
let trails = new Map();    // vehicle id -> [[t_s, x_m, y_m], ...]
let extent = null;         // half the view's width in metres, smoothed so the map does not jump
// the operator's view: zoom (1: the fit), and where it looks when not following the target
const view = { zoom: 1, follow: true, centre: null, drag: null };
const ZOOM_STEP = 1.25, ZOOM_MIN = 0.05, ZOOM_MAX = 40;
const LEAD_S = 10;         // the target's arrow: where it will be in this many seconds at its estimate's velocity
let lastFrame = null;

function colourOf(id, ids) { return COLOURS[ids.indexOf(id) % COLOURS.length]; }

function linkColour(l, tol) {
  if (l.error === null || !l.active) return "#aaa";
  const e = Math.abs(l.error) / (l.unit === "deg" ? tol.angle_deg : tol.distance_m);
  return e <= 1 ? "#2a2" : e <= 3 ? "#e90" : "#d22";
}

function centreOf(f) {
  const t = f.target.estimate || f.target.reported;
  return t ? [t.x_m, t.y_m] : [0, 0];
}

function fit(f, c) {
  let r = 50;
  for (const v of f.vehicles) r = Math.max(r, v.orbit_m * 1.4, Math.hypot(v.x_m - c[0], v.y_m - c[1]) * 1.15);
  extent = extent === null || r > extent ? r : extent + (r - extent) * 0.05;
  return extent;
}

function niceStep(span) {
  const raw = span / 6, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function grid(c, s, W, H, X, Y) {
  const step = niceStep(W / s);
  ctx.strokeStyle = "#eee"; ctx.fillStyle = "#999"; ctx.lineWidth = 1; ctx.font = "11px sans-serif";
  for (let x = Math.floor((c[0] - W / 2 / s) / step) * step; X(x) < W; x += step) {
    ctx.beginPath(); ctx.moveTo(X(x), 0); ctx.lineTo(X(x), H); ctx.stroke();
    ctx.fillText(`${Math.round(x)} E`, X(x) + 2, H - 4);
  }
  for (let y = Math.floor((c[1] - H / 2 / s) / step) * step; Y(y) > 0; y += step) {
    ctx.beginPath(); ctx.moveTo(0, Y(y)); ctx.lineTo(W, Y(y)); ctx.stroke();
    ctx.fillText(`${Math.round(y)} N`, 2, Y(y) - 2);
  }
  ctx.fillStyle = "#555";
  ctx.fillText(`grid ${step} m`, W - 70, 14);
}

function orbits(f, c, s, X, Y, ids) {
  const n = f.vehicles.length, dash = 8;
  f.vehicles.forEach((v, k) => {
    if (!v.active) return;
    ctx.strokeStyle = colourOf(v.id, ids); ctx.lineWidth = 1;
    ctx.setLineDash([dash, dash * (n - 1) || dash]); ctx.lineDashOffset = k * dash;  // shared orbits interleave
    ctx.beginPath(); ctx.arc(X(c[0]), Y(c[1]), v.orbit_m * s, 0, 2 * Math.PI); ctx.stroke();
  });
  ctx.setLineDash([]); ctx.lineDashOffset = 0;
}

function links(f, X, Y) {
  const at = new Map(f.vehicles.map(v => [v.id, v]));
  ctx.font = "11px sans-serif";
  for (const l of f.links) {
    const a = at.get(l.from), b = at.get(l.to);
    const ax = X(a.x_m), ay = Y(a.y_m), bx = X(b.x_m), by = Y(b.y_m);
    ctx.strokeStyle = ctx.fillStyle = linkColour(l, f.tolerances); ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    const ang = Math.atan2(by - ay, bx - ax), hx = bx - 14 * Math.cos(ang), hy = by - 14 * Math.sin(ang);
    ctx.beginPath(); ctx.moveTo(hx, hy);
    ctx.lineTo(hx - 8 * Math.cos(ang - 0.4), hy - 8 * Math.sin(ang - 0.4));
    ctx.lineTo(hx - 8 * Math.cos(ang + 0.4), hy - 8 * Math.sin(ang + 0.4)); ctx.closePath(); ctx.fill();
    if (l.error !== null) ctx.fillText(`${l.error > 0 ? "+" : ""}${l.error.toFixed(1)} ${l.unit}`, (ax + bx) / 2 + 4, (ay + by) / 2 - 4);
  }
}

function vehicles(f, X, Y, ids) {
  ctx.lineWidth = 1.5;
  for (const v of f.vehicles) {
    const col = v.active ? colourOf(v.id, ids) : "#888", pts = trails.get(v.id) || [];
    ctx.strokeStyle = col; ctx.globalAlpha = 0.5; ctx.beginPath();
    pts.forEach(([, x, y], i) => (i ? ctx.lineTo(X(x), Y(y)) : ctx.moveTo(X(x), Y(y))));
    ctx.lineTo(X(v.x_m), Y(v.y_m));
    ctx.stroke(); ctx.globalAlpha = 1;
    const h = v.heading_deg * Math.PI / 180, x = X(v.x_m), y = Y(v.y_m);
    const dx = Math.sin(h), dy = -Math.cos(h);  // compass heading: 0 north (up), 90 east (right)
    ctx.fillStyle = col; ctx.beginPath();
    ctx.moveTo(x + 12 * dx, y + 12 * dy);
    ctx.lineTo(x - 7 * dx - 6 * dy, y - 7 * dy + 6 * dx);
    ctx.lineTo(x - 7 * dx + 6 * dy, y - 7 * dy - 6 * dx); ctx.closePath(); ctx.fill();
    ctx.font = "bold 12px sans-serif";
    ctx.fillText(v.lost_at_s === null ? String(v.id) : `${v.id} LOST`, x + 9, y - 9);
  }
}

function target(f, X, Y) {
  const r = f.target.reported, e = f.target.estimate;
  if (r) { ctx.fillStyle = "#000"; ctx.fillRect(X(r.x_m) - 4, Y(r.y_m) - 4, 8, 8); }
  if (e) {
    const x = X(e.x_m), y = Y(e.y_m);
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(x - 9, y); ctx.lineTo(x + 9, y); ctx.moveTo(x, y - 9); ctx.lineTo(x, y + 9); ctx.stroke();
  }
}

function arrow(x0, y0, x1, y1, colour, width) {
  const ang = Math.atan2(y1 - y0, x1 - x0);
  ctx.strokeStyle = ctx.fillStyle = colour; ctx.lineWidth = width;
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - 10 * Math.cos(ang - 0.45), y1 - 10 * Math.sin(ang - 0.45));
  ctx.lineTo(x1 - 10 * Math.cos(ang + 0.45), y1 - 10 * Math.sin(ang + 0.45)); ctx.closePath(); ctx.fill();
  return [x0, y0, x1, y1].map(v => v.toFixed(1)).join(",");
}

function targetArrow(f, s, X, Y) {
  // the estimate's velocity, drawn from the estimate to where it will be in LEAD_S
  const e = f.target.estimate || f.target.reported, v = f.target.velocity;
  if (!e || !v || Math.hypot(v.east_mps, v.north_mps) * LEAD_S * s < 3) { canvas.dataset.targetArrow = ""; return; }
  canvas.dataset.targetArrow = arrow(X(e.x_m), Y(e.y_m), X(e.x_m + v.east_mps * LEAD_S), Y(e.y_m + v.north_mps * LEAD_S),
                                     "#c0c", 3);
}

function windArrow(f) {
  // the wind the law flies by, in a corner: the air moving this way, 6 px per m/s
  const w = f.wind, cx = 60, cy = 60;
  ctx.fillStyle = "#555"; ctx.font = "11px sans-serif";
  if (!w) { ctx.fillText("no wind estimate", 10, 20); canvas.dataset.windArrow = ""; return; }
  const k = 6, x1 = cx + w.east_mps * k, y1 = cy - w.north_mps * k;
  ctx.strokeStyle = "#ccc"; ctx.lineWidth = 1; ctx.beginPath(); ctx.arc(cx, cy, 5 * k, 0, 2 * Math.PI); ctx.stroke();
  canvas.dataset.windArrow = Math.hypot(w.east_mps, w.north_mps) * k < 3 ? "" : arrow(cx, cy, x1, y1, "#08c", 3);
  ctx.fillStyle = "#555"; ctx.fillText(`wind ${Math.hypot(w.east_mps, w.north_mps).toFixed(1)} m/s (circle: 5 m/s)`, 10, 2 * cy + 14);
}

function draw(f) {
  const W = canvas.width, H = canvas.height, ids = f.vehicles.map(v => v.id);
  const aim = centreOf(f), fitted = fit(f, aim);
  if (view.follow || view.centre === null) view.centre = aim;
  const c = view.centre, s = Math.min(W, H) / (2 * fitted) * view.zoom;  // pixels per metre
  const X = x => W / 2 + (x - c[0]) * s, Y = y => H / 2 - (y - c[1]) * s;
  Object.assign(canvas.dataset, { centreXM: c[0].toFixed(2), centreYM: c[1].toFixed(2), pxPerM: s.toFixed(5),
                                  follow: String(view.follow), zoom: view.zoom.toFixed(4) });
  ctx.clearRect(0, 0, W, H);
  grid(c, s, W, H, X, Y);
  orbits(f, aim, s, X, Y, ids);
  links(f, X, Y);
  vehicles(f, X, Y, ids);
  target(f, X, Y);
  targetArrow(f, s, X, Y);
  windArrow(f);
}

// ----- zoom, pan, follow: the operator's, kept across frames -------------------------------
function canvasScale() { return canvas.width / canvas.getBoundingClientRect().width; }  // canvas px per CSS px
function redraw() { if (lastFrame) draw(lastFrame); $("follow").checked = view.follow; }

function zoomBy(factor, px, py) {
  // about the canvas point (px, py): the metre under it stays under it
  const z = Math.min(ZOOM_MAX, Math.max(ZOOM_MIN, view.zoom * factor));
  if (lastFrame && view.centre && px !== undefined && !view.follow) {  // following: about the target
    const s = Number(canvas.dataset.pxPerM), s2 = s * z / view.zoom, W = canvas.width, H = canvas.height;
    const mx = view.centre[0] + (px - W / 2) / s, my = view.centre[1] - (py - H / 2) / s;
    view.centre = [mx - (px - W / 2) / s2, my + (py - H / 2) / s2];
  }
  view.zoom = z; redraw();
}

canvas.addEventListener("wheel", ev => {
  ev.preventDefault();
  const r = canvas.getBoundingClientRect(), k = canvasScale();
  zoomBy(ev.deltaY < 0 ? ZOOM_STEP : 1 / ZOOM_STEP, (ev.clientX - r.left) * k, (ev.clientY - r.top) * k);
}, { passive: false });
canvas.addEventListener("pointerdown", ev => {
  if (!view.centre) return;
  view.drag = { x: ev.clientX, y: ev.clientY, centre: view.centre.slice() };
  canvas.setPointerCapture(ev.pointerId);
});
canvas.addEventListener("pointermove", ev => {
  if (!view.drag) return;
  const s = Number(canvas.dataset.pxPerM) / canvasScale();  // CSS px per metre
  const dx = ev.clientX - view.drag.x, dy = ev.clientY - view.drag.y;
  if (view.follow && Math.hypot(dx, dy) < 3) return;  // a click, not a drag
  view.follow = false;
  view.centre = [view.drag.centre[0] - dx / s, view.drag.centre[1] + dy / s];
  redraw();
});
canvas.addEventListener("pointerup", () => { view.drag = null; });
$("zoom-in").addEventListener("click", () => zoomBy(ZOOM_STEP));
$("zoom-out").addEventListener("click", () => zoomBy(1 / ZOOM_STEP));
$("follow").addEventListener("change", () => {
  view.follow = $("follow").checked;
  redraw();
});

function cell(tr, text) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); return td; }
function xy(p) { return p ? `${p.x_m.toFixed(1)} E, ${p.y_m.toFixed(1)} N` : "-"; }

function tables(f) {
  const ids = f.vehicles.map(v => v.id), body = $("vehicles").tBodies[0];
  body.replaceChildren(...f.vehicles.map(v => {
    const tr = document.createElement("tr");
    tr.dataset.id = v.id; tr.dataset.xM = v.x_m; tr.dataset.yM = v.y_m;
    if (v.lost_at_s !== null) tr.className = "lost";
    const id = cell(tr, String(v.id)), sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = colourOf(v.id, ids); id.prepend(sw);
    cell(tr, v.mode || "-").className = "mode";
    cell(tr, v.range_error_m.toFixed(2)).className = "range-error";
    cell(tr, `${v.heading_deg.toFixed(0)}°`);
    return tr;
  }));
  $("links").tBodies[0].replaceChildren(...f.links.map(l => {
    const tr = document.createElement("tr");
    cell(tr, `${l.from}→${l.to}`); cell(tr, l.layer);
    cell(tr, l.error === null ? "-" : `${l.error.toFixed(1)} ${l.unit}`).style.color = linkColour(l, f.tolerances);
    return tr;
  }));
  for (const [key, el] of [["reported", $("target-reported")], ["estimate", $("target-estimate")]]) {
    el.textContent = xy(f.target[key]);
    el.dataset.xM = f.target[key] ? f.target[key].x_m : "";
  }
  const lost = Object.entries(f.lost);
  $("lost").textContent = lost.length ? "lost: " + lost.map(([id, t]) => `vehicle ${id} at ${t.toFixed(1)} s`).join(", ") : "";
  $("warnings").replaceChildren(...f.warnings.map(w => { const li = document.createElement("li"); li.textContent = w; return li; }));
}

function speed(v) {
  if (!v) return "-";
  const to = (Math.atan2(v.east_mps, v.north_mps) * 180 / Math.PI + 360) % 360;
  return `${Math.hypot(v.east_mps, v.north_mps).toFixed(1)} m/s to ${to.toFixed(0)}°`;
}

function airRows(f) {
  const w = f.wind, tv = f.target.velocity;
  $("wind").textContent = w ? `${speed(w)} (${w.source})` : "none (the paper's law flies without one)";
  $("wind").dataset.eastMps = w ? w.east_mps : ""; $("wind").dataset.northMps = w ? w.north_mps : "";
  $("target-velocity").textContent = speed(tv);
  $("target-velocity").dataset.eastMps = tv ? tv.east_mps : ""; $("target-velocity").dataset.northMps = tv ? tv.north_mps : "";
}

function render(f) {
  lastFrame = f;
  $("mission").textContent = f.mission;
  $("time").textContent = `t ${f.t_s.toFixed(1)} s`; $("time").dataset.tS = f.t_s;
  $("state").textContent = `formation: ${f.formation}`; $("state").dataset.state = f.formation;
  draw(f);
  tables(f);
  airRows(f);
}

function addTrail(t_s, points) {
  for (const [id, x, y] of points) {
    const t = trails.get(id) || [];
    if (t.length && t[t.length - 1][0] > t_s) t.length = 0;  // time went back: a new run
    t.push([t_s, x, y]);
    while (t[0][0] < t_s - TRAIL_S) t.shift();
    trails.set(id, t);
  }
}
function framePoints(f) { return f.vehicles.map(v => [v.id, v.x_m, v.y_m]); }

function live() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { $("link").textContent = "live"; };
  ws.onmessage = ev => {
    const m = JSON.parse(ev.data);
    if (m.kind === "trail") { trails = new Map(); m.trail.forEach(t => addTrail(t.t_s, t.p)); }
    else if (m.kind === "frame") { addTrail(m.frame.t_s, framePoints(m.frame)); render(m.frame); }
  };
  ws.onclose = () => { $("link").textContent = "disconnected: the run has ended (or not begun)"; setTimeout(live, 1000); };
}

async function replay() {
  const data = await (await fetch("/replay.json")).json(), frames = data.frames, slider = $("slider");
  $("replay").hidden = false; $("link").textContent = `replay of ${data.source}`;
  slider.max = String(frames.length - 1);
  const show = i => {
    trails = new Map(); extent = null;
    let first = i;
    while (first > 0 && frames[first - 1].t_s >= frames[i].t_s - TRAIL_S) first--;
    frames.slice(first, i + 1).forEach(f => addTrail(f.t_s, framePoints(f)));
    render(frames[i]);
  };
  slider.addEventListener("input", () => show(Number(slider.value)));
  let timer = null;
  $("play").addEventListener("click", () => {
    if (timer !== null) { clearInterval(timer); timer = null; $("play").textContent = "play"; return; }
    $("play").textContent = "pause";
    timer = setInterval(() => {
      const i = Math.min(Number(slider.value) + 1, frames.length - 1);
      slider.value = String(i); show(i);
      if (i === frames.length - 1) $("play").click();
    }, 50);  // frames are 0.2 s apart: four times real time
  });
  if (frames.length) show(0);
}

fetch("/info.json").then(r => r.json()).then(info => (info.mode === "replay" ? replay() : live()));

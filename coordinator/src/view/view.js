// The live view of one swarm run: everything comes from /events (server-sent
// events; see coordinator/src/view/server.rs). No library, no build step.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const view = { arena: null, agents: {}, alive: {}, curve: [], faults: [], refused: 0 };

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVG, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}

function colour(id) {
  return `hsl(${(id * 137.5) % 360}, 65%, 62%)`;
}

function agentAlive(id) {
  return view.alive[`agent/${id}`];
}

function fmt(x, digits) {
  return x === null || x === undefined ? "–" : Number(x).toFixed(digits);
}

// ---- the arena ----
let drawnSide = null;

function drawArena() {
  const a = view.arena;
  if (!a) return;
  const svg = document.getElementById("arena");
  const half = a.arena_side_m / 2;
  if (drawnSide !== a.arena_side_m) {
    const m = a.arena_side_m * 0.05;
    svg.setAttribute("viewBox", `${-half - m} ${-half - m} ${2 * (half + m)} ${2 * (half + m)}`);
    for (const id of ["walls", "inside-rect"]) {
      const r = document.getElementById(id);
      r.setAttribute("x", -half); r.setAttribute("y", -half);
      r.setAttribute("width", 2 * half); r.setAttribute("height", 2 * half);
    }
    drawnSide = a.arena_side_m;
  }
  const bodies = document.getElementById("bodies");
  const labels = document.getElementById("labels");
  for (const r of a.robots) {
    let g = document.getElementById(`robot-${r.id}`);
    if (!g) {
      g = el("g", { id: `robot-${r.id}`, class: "robot", "data-id": r.id }, bodies);
      for (const s of a.sensors) {
        el("line", { class: "ray", x1: s.x, y1: s.y, x2: s.x, y2: s.y }, g);
      }
      el("circle", { cx: 0, cy: 0, r: a.robot_radius_m, fill: colour(r.id) }, g);
      el("line", { class: "heading", x1: 0, y1: 0, x2: a.robot_radius_m, y2: 0 }, g);
      const t = el("text", { id: `label-${r.id}` }, labels);
      t.textContent = r.id;
    }
    // A robot that left (a planned leave, SPEC §9.3) is away, not dead: out
    // of the arena until a new agent brings it back.
    const away = r.away === true;
    const alive = !away && r.alive && agentAlive(r.id) !== false;
    const state = (view.agents[r.id] || {}).state || "unknown";
    g.setAttribute("class", `robot state-${state}${away ? " away" : alive ? "" : " dead"}`);
    g.setAttribute("data-away", away);
    g.setAttribute("data-x", r.x.toFixed(4));
    g.setAttribute("data-y", r.y.toFixed(4));
    g.setAttribute("data-heading", r.heading.toFixed(4));
    g.setAttribute("data-alive", alive);
    g.setAttribute("transform", `translate(${r.x} ${r.y}) rotate(${(r.heading * 180) / Math.PI})`);
    const rays = g.querySelectorAll(".ray");
    a.sensors.forEach((s, i) => {
      const d = (s.direction_deg * Math.PI) / 180;
      const reach = a.sensor_range_m;
      const ray = rays[i];
      ray.setAttribute("x2", s.x + reach * Math.cos(d));
      ray.setAttribute("y2", s.y + reach * Math.sin(d));
      const value = r.ir[i] || 0;
      ray.setAttribute("stroke-opacity", (0.08 + 0.92 * Math.min(1, value / 4095)).toFixed(3));
    });
    const label = document.getElementById(`label-${r.id}`);
    label.setAttribute("class", away ? "away" : "");
    label.setAttribute("x", r.x);
    label.setAttribute("y", -r.y);
  }
  drawRadio(a);
  const moving = a.robots.filter((r) => Math.abs(r.wheels[0]) + Math.abs(r.wheels[1]) > 0.01).length;
  document.getElementById("arena-info").textContent =
    `tick ${a.tick}, ${a.sim_time_s.toFixed(1)} s simulated, ${a.robots.length} robots, ${moving} moving`;
}

/** A faint line between every two robots that hear each other now (SPEC §9.2). */
function drawRadio(a) {
  const radio = document.getElementById("radio");
  const at = new Map(a.robots.filter((r) => r.away !== true).map((r) => [r.id, r]));
  const lines = [];
  for (const r of at.values()) {
    for (const q of r.hears || []) {
      const o = at.get(q);
      if (!o || q <= r.id) continue;
      lines.push(el("line", { x1: r.x, y1: r.y, x2: o.x, y2: o.y, "data-pair": `${r.id}-${q}` }));
    }
  }
  radio.replaceChildren(...lines);
  radio.setAttribute("data-range", a.radio_range_m ?? "");
}

/** Whether robot `id` is away from the arena (its agent left; the world says so). */
function isAway(id) {
  return !!(view.arena && view.arena.robots.some((r) => r.id === id && r.away === true));
}

// ---- the robots table ----
/** Each held particle's neighbourhood size at its last move, as "particle:size". */
function neighbours(s) {
  const n = s.neighbourhoods || {};
  const keys = Object.keys(n);
  return keys.length ? keys.map((p) => `${p}:${n[p]}`).join(" ") : "–";
}

function drawRobots() {
  const ids = new Set();
  if (view.arena) view.arena.robots.forEach((r) => ids.add(r.id));
  Object.keys(view.agents).forEach((id) => ids.add(Number(id)));
  Object.keys(view.alive).forEach((k) => { if (k.startsWith("agent/")) ids.add(Number(k.slice(6))); });
  const body = document.querySelector("#robots tbody");
  const sorted = [...ids].sort((x, y) => x - y);
  body.replaceChildren(...sorted.map((id) => {
    const s = view.agents[id] || {};
    const away = isAway(id);
    const alive = agentAlive(id);
    const tr = document.createElement("tr");
    tr.id = `row-${id}`;
    tr.className = away ? "away" : alive === false ? "dead" : "";
    const late = s.timing ? `${fmt(s.timing.mean_late_s * 1e3, 1)} / ${fmt(s.timing.max_late_s * 1e3, 1)}` : "–";
    const status = away ? "away" : alive === undefined ? "?" : alive ? "alive" : "dead";
    const cells = [id, status, s.state || "–",
      s.iteration ?? "–", s.slot ?? "–", s.particle ?? "–",
      s.particles ? s.particles.join(" ") : "–", neighbours(s), fmt(s.best_fitness, 3), s.evaluations ?? "–", late];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    return tr;
  }));
  const agents = Object.keys(view.alive).filter((k) => k.startsWith("agent/"));
  const up = agents.filter((k) => view.alive[k]).length;
  const gone = sorted.filter(isAway).length;
  document.getElementById("summary").textContent =
    `${up} of ${agents.length} agents alive` + (gone ? `, ${gone} away` : "") +
    (view.alive["world/0"] ? ", world up" : "") +
    (view.refused ? `, ${view.refused} telemetry messages refused` : "");
}

// ---- the learning curve ----
function drawCurve() {
  const rows = view.curve;
  const W = 420, H = 240, L = 40, R = 10, T = 10, B = 30;
  const axes = document.getElementById("axes");
  const points = document.getElementById("points");
  axes.replaceChildren();
  points.replaceChildren();
  if (rows.length === 0) return;
  const last = rows[rows.length - 1].iteration;
  const lo = Math.min(0, ...rows.map((r) => r.mean));
  const hi = Math.max(...rows.map((r) => r.best), lo + 1e-9) * 1.05;
  const x = (i) => L + ((W - L - R) * (i - 1)) / Math.max(1, last - 1);
  const y = (f) => H - B - ((H - T - B) * (f - lo)) / (hi - lo);
  el("line", { class: "axis", x1: L, y1: H - B, x2: W - R, y2: H - B }, axes);
  el("line", { class: "axis", x1: L, y1: T, x2: L, y2: H - B }, axes);
  for (const f of [lo, (lo + hi) / 2, hi]) {
    el("text", { x: L - 4, y: y(f), "text-anchor": "end", "dominant-baseline": "middle" }, axes).textContent = f.toFixed(2);
  }
  for (const i of [1, last]) {
    el("text", { x: x(i), y: H - B + 14, "text-anchor": "middle" }, axes).textContent = i;
  }
  el("text", { x: (L + W) / 2, y: H - 4, "text-anchor": "middle" }, axes).textContent = "iteration";
  document.getElementById("curve-best").setAttribute("points", rows.map((r) => `${x(r.iteration)},${y(r.best)}`).join(" "));
  document.getElementById("curve-mean").setAttribute("points", rows.map((r) => `${x(r.iteration)},${y(r.mean)}`).join(" "));
  for (const r of rows) {
    const c = el("circle", { class: "point", cx: x(r.iteration), cy: y(r.best), r: 3,
      "data-iteration": r.iteration, "data-best": r.best }, points);
    el("title", {}, c).textContent = `iteration ${r.iteration}: best ${r.best.toFixed(4)}, mean ${r.mean.toFixed(4)}, ${r.evaluations} evaluations`;
  }
  const end = rows[rows.length - 1];
  document.getElementById("curve-info").textContent =
    `iteration ${end.iteration}: best ${end.best.toFixed(3)}, mean ${end.mean.toFixed(3)}, best so far ${end.best_so_far.toFixed(3)}, ${end.evaluations} evaluations`;
}

// ---- faults ----
function drawFaults() {
  const list = document.getElementById("faults");
  list.replaceChildren(...view.faults.slice().reverse().map((f) => {
    const li = document.createElement("li");
    li.className = `fault kind-${f.kind}`;
    const src = document.createElement("span");
    src.className = "source";
    src.textContent = `${f.source}: `;
    li.append(src, f.detail);
    return li;
  }));
  document.getElementById("faults-info").textContent = view.faults.length ? `${view.faults.length}` : "none";
}

// ---- the stream ----
let pending = false;
function redraw() {
  if (pending) return;
  pending = true;
  // A timer, not requestAnimationFrame: it also runs in a hidden or headless page.
  setTimeout(() => {
    pending = false;
    drawArena(); drawRobots(); drawCurve(); drawFaults();
  }, 50);
}

function connect() {
  const conn = document.getElementById("conn");
  const es = new EventSource("/events");
  es.onopen = () => { conn.textContent = "live"; conn.className = "conn up"; };
  es.onerror = () => { conn.textContent = "reconnecting…"; conn.className = "conn down"; };
  const on = (kind, f) => es.addEventListener(kind, (e) => { f(JSON.parse(e.data)); redraw(); });
  // A (re)connection starts with the whole snapshot: start afresh.
  on("hello", (d) => {
    view.agents = {}; view.alive = {}; view.curve = []; view.faults = [];
    view.refused = d.refused;
    document.getElementById("run").textContent = d.run;
    document.title = `Swarm ${d.run}`;
  });
  on("alive", (d) => { view.alive[`${d.role}/${d.id}`] = d.alive; });
  on("arena", (d) => { view.arena = d; });
  on("agent", (d) => { view.agents[d.robot] = d; });
  on("iteration", (d) => {
    view.curve = view.curve.filter((r) => r.iteration !== d.iteration);
    view.curve.push(d);
    view.curve.sort((p, q) => p.iteration - q.iteration);
  });
  on("fault", (d) => { view.faults.push(d); if (view.faults.length > 500) view.faults.shift(); });
}

connect();

// The operator station page: one WebSocket for state (about 10 Hz) and events; commands as HTTP POSTs.
import { MapView } from "./map.js";
import { Gauge } from "./gauges.js";

const $ = (id) => document.getElementById(id);
const SERVICES = ["verdandi", "njord", "frigg", "vslam"];
const ROUTINE = new Set(["published"]); // the services' publish counts at the end
const LOG_ROWS = 3000; // the event log keeps its newest rows
const KEYS = {
  w: ["surge", 1], arrowup: ["surge", 1], s: ["surge", -1], arrowdown: ["surge", -1],
  e: ["sway", 1], q: ["sway", -1], d: ["yaw_rate", 1], arrowright: ["yaw_rate", 1],
  a: ["yaw_rate", -1], arrowleft: ["yaw_rate", -1], f: ["heave", 1], r: ["heave", -1],
};
const SPEED = { surge: 0.3, sway: 0.2, heave: 0.2, yaw_rate: 0.2 };

const ui = {
  ws: null, client: null, origin: { north: 0, east: 0 }, commands: true, replay: false,
  state: null, manualHeld: false, keys: new Set(), waypoints: [], proposal: null, events: [], mapSet: false,
  pendingEvents: [], renderQueued: false, clearLog: false,
  endDepth: 0, replans: 0, manualVersion: 0,
};
window.ui = ui; // for the tests and the console

const map = new MapView($("map"));
const gauges = {};
function setupGauges() {
  const g = $("gauges");
  gauges.depth = new Gauge(g, "depth", "depth", "m", 2);
  gauges.altitude = new Gauge(g, "altitude", "altitude", "m", 2);
  gauges.heading = new Gauge(g, "heading", "heading", "°", 1, { min: 0, max: 360 });
  gauges.speed = new Gauge(g, "speed", "speed", "m/s", 2, { min: 0 });
  gauges.battery = new Gauge(g, "battery", "battery", "%", 1, { min: 0, max: 100 });
  gauges.tether = new Gauge(g, "tether", "tether tension", "N", 0, { min: 0 });
  gauges.quality = new Gauge(g, "quality", "nav quality", "", 2, { min: 0, max: 1 });
  gauges.posstd = new Gauge(g, "posstd", "position σ", "m", 2, { min: 0 });
}
setupGauges();

// ------------------------------------------------------------------ the link
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ui.ws = ws;
  ws.onmessage = (m) => {
    const msg = JSON.parse(m.data);
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "state") onState(msg);
    else if (msg.type === "manual_reply") onManualReply(msg);
    else if (msg.type === "error") result("cmd-result", false, msg.message);
  };
  ws.onclose = () => {
    setPill($("link"), "bad", "disconnected");
    ui.manualHeld = false;
    setTimeout(connect, 1000);
  };
}

function send(obj) {
  if (ui.ws && ui.ws.readyState === WebSocket.OPEN) ui.ws.send(JSON.stringify(obj));
}

function onHello(h) {
  ui.client = h.client;
  ui.commands = h.commands;
  ui.replay = h.replay;
  $("vehicle-name").textContent = h.vehicle + (h.replay ? " (replay)" : "");
  $("replay-bar").classList.toggle("hidden", !h.replay);
  for (const b of document.querySelectorAll("#modes-panel button, #commands-panel button")) b.disabled = !h.commands;
  setupButtons(h.buttons, h.templates);
  if (h.map && h.map.name) setMap(h.map);
}

function setMap(m) {
  ui.origin = m.origin;
  ui.map = m;
  ui.endDepth = m.end ? m.end.depth : 0;
  $("origin").textContent = `N ${m.origin.north.toFixed(0)}, E ${m.origin.east.toFixed(0)}`;
  map.setStatic(m);
  if (!ui.mapSet) { // once, when the layout has settled; ui.fitted says the view is done moving by itself
    ui.mapSet = true;
    setTimeout(() => { map.fitAll(); map.setFollow(true); ui.fitted = true; }, 50);
  }
}

// ------------------------------------------------------------------ state
function setPill(e, cls, text) {
  e.className = `pill ${cls}`;
  e.textContent = text;
}

function fmt(v, d = 1) { return v === null || v === undefined ? "–" : Number(v).toFixed(d); }

// A state message updates the model at once (the latest state, the events, the track: all incremental, so none
// may be skipped) and asks for one render before the next paint. Messages that arrive while the page is busy
// (a loaded machine, a hidden tab) fold into that one render instead of each re-laying-out the page.
function onState(st) {
  ui.state = st;
  if (st.epoch !== ui.epoch) { // a replay seeked: the server sends the log afresh
    ui.epoch = st.epoch;
    ui.events = [];
    ui.pendingEvents = [];
    ui.clearLog = true;
  }
  if (st.map) setMap(st.map);
  map.addTrack(st.track);
  for (const ev of st.events) {
    ui.events.push(ev);
    ui.pendingEvents.push(ev);
  }
  if (ui.pendingEvents.length > LOG_ROWS) ui.pendingEvents.splice(0, ui.pendingEvents.length - LOG_ROWS);
  const holder = st.manual && st.manual.holder;
  if (ui.manualHeld && holder !== ui.client && st.manual.version > ui.manualVersion) { // newer than our take
    ui.manualHeld = false;
    result("mode-result", false, `manual control lost: ${st.manual.last_release || "released"}`);
  }
  if (st.replay) ui.replayInfo = st.replay;
  const g = st.gauges; // values and histories every message: a sparkline has a point per state
  gauges.depth.set(g.depth);
  gauges.altitude.set(g.altitude, g.altitude !== null && g.altitude < 0.5);
  gauges.heading.set(g.heading_deg);
  gauges.speed.set(g.speed);
  gauges.battery.set(g.battery_soc === null ? null : 100 * g.battery_soc, g.battery_low);
  gauges.tether.opts.line = g.tether_threshold_n;
  gauges.tether.set(g.tether_n, g.tether_alarm);
  gauges.quality.set(st.njord ? st.njord.quality : null, st.njord && st.njord.quality < 0.5);
  gauges.posstd.set(st.njord ? st.njord.pos_std_m : null);
  if (!ui.renderQueued) {
    ui.renderQueued = true;
    requestAnimationFrame(render);
  }
}

function setText(e, text) { if (e.textContent !== text) e.textContent = text; }

function render() {
  ui.renderQueued = false;
  const st = ui.state;
  // status bar
  const sv = $("services");
  if (!sv.childElementCount) {
    for (const s of SERVICES) {
      const p = document.createElement("span");
      p.id = `svc-${s}`;
      p.textContent = s;
      sv.appendChild(p);
    }
  }
  for (const s of SERVICES) {
    const p = $(`svc-${s}`), alive = st.services[s];
    const cls = `pill ${alive === undefined ? "" : alive ? "ok" : "bad"}`;
    if (p.className !== cls) {
      p.className = cls;
      p.title = alive === undefined ? "no token seen" : alive ? "liveliness token present" : "token lost";
    }
  }
  setText($("sim-time"), fmt(st.sim.t_s, 1));
  setText($("sim-step"), String(st.sim.step ?? "–"));
  const ms = st.mission;
  setText($("mission-state"), ms ? ms.state + (ms.end_state ? ` (${ms.end_state})` : "") : "–");
  setText($("njord-mode"), st.njord ? st.njord.mode : "–");
  const al = $("njord-alarm");
  const alarmText = st.njord && (st.njord.alarm || (st.njord.saturated ? "thrust saturated" : ""));
  al.classList.toggle("hidden", !alarmText);
  setText(al, alarmText || "");
  if (st.replay) setPill($("link"), "warn", st.replay.playing ? `replay ▶ ${st.replay.speed}×` : "replay paused");
  else if (st.sim.final) setPill($("link"), "warn", `run over: ${st.sim.reason}`);
  else if (st.link.stale) setPill($("link"), "bad", st.link.age_s === null ? "no data" : `STALE ${fmt(st.link.age_s, 1)} s`);
  else setPill($("link"), "ok", st.sim.lockstep ? "live · lockstep" : "live · real time");
  const mi = $("manual-indicator");
  const holder = st.manual && st.manual.holder;
  mi.classList.toggle("hidden", !holder);
  setText(mi, holder === ui.client ? "MANUAL: you drive" : holder ? "MANUAL: another page drives" : "");
  for (const b of document.querySelectorAll("#mode-buttons button")) {
    b.classList.toggle("active", !!st.njord && b.dataset.mode === st.njord.mode);
  }
  // plan
  if (ms) {
    setText($("plan-action"), ms.action);
    setText($("plan-layer"), ms.layer);
    setText($("plan-behaviour"), ms.behaviour || "–");
    setText($("plan-replans"), String(ms.replans));
    const ol = $("plan-steps");
    const key = ms.plan.join("|") + "#" + ms.plan_index;
    if (ol.dataset.key !== key) {
      ol.dataset.key = key;
      ol.replaceChildren();
      ms.plan.forEach((s, i) => {
        const li = document.createElement("li");
        li.textContent = s;
        li.className = i < ms.plan_index ? "done" : i === ms.plan_index && ms.state === "running" ? "current" : "";
        ol.appendChild(li);
      });
    }
  }
  for (const g of Object.values(gauges)) if (g.dirty) g.draw();
  map.update(st);
  addEvents();
  if (st.replay) onReplay(st.replay);
}

// ------------------------------------------------------------------ event log
function eventClass(ev) { // "k-<kind>" (not the bare kind: "alarm" is also the status bar's badge class)
  if (ev.source === "gui") return "k-gui";
  if (["alarm", "alarm_cleared", "plan", "collision"].includes(ev.kind)) return `k-${ev.kind}`;
  if (ev.data && ev.data.layer === "reactive") return "k-reactive";
  return "";
}

// the events since the last render, appended in one go: the log's scroll position is read once, before any
// write (reading it after each appended row forced a layout per event)
function addEvents() {
  const log = $("event-log");
  if (ui.clearLog) {
    ui.clearLog = false;
    log.replaceChildren();
    $("replans").querySelector("tbody").replaceChildren();
  }
  if (!ui.pendingEvents.length) return;
  const atBottom = log.scrollTop + log.clientHeight >= log.scrollHeight - 20;
  const rows = document.createDocumentFragment();
  for (const ev of ui.pendingEvents) rows.appendChild(eventRow(ev));
  ui.pendingEvents = [];
  log.appendChild(rows);
  for (let n = log.childElementCount - LOG_ROWS; n > 0; n--) log.removeChild(log.firstChild);
  if (atBottom) log.scrollTop = log.scrollHeight;
  $("log-count").textContent = `${ui.events.length} events`;
}

function eventRow(ev) {
  if (ev.kind === "plan") addReplan(ev);
  if (ev.kind === "plan" && ev.data && ev.data.layer === "path") { // an A* path: "(n,e) (n,e) ..." absolute
    const pts = [...(ev.message || "").matchAll(/\((-?[\d.]+),\s*(-?[\d.]+)\)/g)]
      .map((m) => ({ north: Number(m[1]) - ui.origin.north, east: Number(m[2]) - ui.origin.east }));
    map.setPath(pts);
  }
  if (ev.source === "frigg" && ev.kind === "goal_request" && ev.data && ev.data.request === "end" && ui.pendingEnd) {
    map.setEnd(ui.pendingEnd);
  }
  const row = document.createElement("div");
  row.className = `ev ${eventClass(ev)}`;
  row.dataset.kind = ev.kind;
  row.dataset.source = ev.source;
  if (ROUTINE.has(ev.kind) && !$("log-all").checked) row.classList.add("hidden", "routine");
  else if (ROUTINE.has(ev.kind)) row.classList.add("routine");
  const extra = ev.data && Object.keys(ev.data).length
    ? " " + Object.entries(ev.data).filter(([k]) => !k.startsWith("rov/")).slice(0, 6).map(([k, v]) => `${k}=${v}`).join(" ")
    : "";
  row.innerHTML = `<span class="t"></span><span class="src"></span><span class="kind"></span><span class="msg"></span>`;
  row.children[0].textContent = fmt(ev.t_s, 1);
  row.children[1].textContent = ev.source;
  row.children[2].textContent = ev.kind;
  row.children[3].textContent = (ev.message || "") + extra;
  return row;
}

function addReplan(ev) {
  const d = ev.data || {};
  const tr = document.createElement("tr");
  for (const v of [fmt(ev.t_s, 1), d.layer, d.reason, d.method, d.length, d.expanded, d.generated]) {
    const td = document.createElement("td");
    td.textContent = v ?? "";
    tr.appendChild(td);
  }
  tr.title = ev.message;
  $("replans").querySelector("tbody").appendChild(tr);
}

$("log-all").addEventListener("change", () => {
  for (const r of document.querySelectorAll("#event-log .routine")) r.classList.toggle("hidden", !$("log-all").checked);
});

// ------------------------------------------------------------------ commands
function result(id, ok, text) {
  const e = $(id);
  e.className = `result ${ok ? "ok" : "bad"}`;
  e.textContent = text;
}

async function post(path, body, resultId = "cmd-result") {
  result(resultId, true, "sending…");
  let r, out;
  try {
    r = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    out = await r.json();
  } catch (e) {
    result(resultId, false, `request failed: ${e}`);
    return null;
  }
  if (r.status === 422) result(resultId, false, `rejected (422): ${out.detail}`);
  else if (!r.ok) result(resultId, false, `error ${r.status}: ${out.detail}`);
  else result(resultId, out.ok, `${out.ok ? "accepted" : "refused"}: ${out.message}`);
  return { status: r.status, ...out };
}
window.post = post;

async function setMode(mode) {
  if (mode === "manual") {
    const r = await post("/api/mode", { mode: "manual" }, "mode-result");
    if (r && r.ok) send({ type: "take" });
    return;
  }
  if (ui.manualHeld) { send({ type: "release" }); ui.manualHeld = false; }
  const body = { mode };
  if (mode === "waypoint") {
    if (!ui.waypoints.length) {
      result("mode-result", false, "place waypoints on the map first (click mode: add waypoint)");
      return;
    }
    const depth = Number($("wp-depth").value);
    body.waypoints = ui.waypoints.map((w) => [w.north + ui.origin.north, w.east + ui.origin.east, w.depth ?? depth]);
    body.speed = Number($("wp-speed").value);
  }
  await post("/api/mode", body, "mode-result");
}

for (const b of document.querySelectorAll("#mode-buttons button")) b.addEventListener("click", () => setMode(b.dataset.mode));

function onManualReply(m) {
  if (m.message === "released") return;
  ui.manualHeld = m.ok && m.message === "manual control taken" ? true : ui.manualHeld && m.ok;
  if (m.ok) ui.manualVersion = m.version;
  $("manual-help").classList.toggle("hidden", !ui.manualHeld);
  if (!m.ok) result("mode-result", false, m.message);
  else if (ui.manualHeld) result("mode-result", true, "manual: you drive (keys or gamepad); release = zero command");
}

function setupButtons(buttons, templates) {
  const box = $("event-buttons");
  box.replaceChildren();
  for (const [label, ev] of Object.entries(buttons)) {
    const b = document.createElement("button");
    b.textContent = label;
    b.dataset.event = ev.event;
    b.disabled = !ui.commands;
    b.addEventListener("click", () => {
      const body = structuredClone(ev);
      if (body.event === "new_obstacle") { // the sonar sees an obstacle 4 m ahead of the vehicle
        const v = ui.state && (ui.state.nav || ui.state.truth);
        if (!v) { result("cmd-result", false, "no vehicle position yet"); return; }
        body.obstacle.id = 900 + Math.floor(Math.random() * 99);
        body.obstacle.north = v.north + ui.origin.north + 4 * Math.cos(v.heading);
        body.obstacle.east = v.east + ui.origin.east + 4 * Math.sin(v.heading);
        body.obstacle.depth = v.depth;
      }
      post("/api/inject", body);
    });
    box.appendChild(b);
  }
  const sel = $("inject-type");
  sel.replaceChildren();
  for (const k of Object.keys(templates)) {
    const o = document.createElement("option");
    o.value = o.textContent = k;
    sel.appendChild(o);
  }
  const fill = () => { $("inject-json").value = JSON.stringify(templates[sel.value]); };
  sel.onchange = fill;
  fill();
}

$("inject-send").addEventListener("click", () => {
  let body;
  try { body = JSON.parse($("inject-json").value); } catch (e) {
    result("cmd-result", false, `not JSON: ${e.message}`);
    return;
  }
  post("/api/inject", body);
});
$("btn-del-op").addEventListener("click", () => post("/api/goal", { delete_operation: Number($("del-op").value) }));

// ------------------------------------------------------------------ the map's clicks
map.onMove = (p) => { $("cursor-pos").textContent = `N ${p.north.toFixed(1)} E ${p.east.toFixed(1)}`; };
map.onClick = (p) => {
  const mode = $("click-mode").value;
  if (mode === "goal") {
    ui.proposal = p;
    map.propose(p);
    $("confirm-text").textContent = `N ${p.north.toFixed(1)} m, E ${p.east.toFixed(1)} m`;
    $("confirm-depth").value = ui.endDepth;
    $("confirm").classList.remove("hidden");
  } else if (mode === "waypoint") {
    ui.waypoints.push({ north: p.north, east: p.east });
    wpChanged();
  }
};
map.onWaypointsEdited = (wps) => { ui.waypoints = wps; $("wp-count").textContent = wps.length; };
function wpChanged() {
  map.setWaypoints(ui.waypoints);
  $("wp-count").textContent = ui.waypoints.length;
}
$("wp-undo").addEventListener("click", () => { ui.waypoints.pop(); wpChanged(); });
$("wp-clear").addEventListener("click", () => { ui.waypoints = []; wpChanged(); });
$("confirm-cancel").addEventListener("click", () => {
  ui.proposal = null;
  map.propose(null);
  $("confirm").classList.add("hidden");
});
$("confirm-send").addEventListener("click", async () => {
  const p = ui.proposal;
  if (!p) return;
  const depth = Number($("confirm-depth").value);
  $("confirm").classList.add("hidden");
  ui.pendingEnd = { north: p.north, east: p.east, depth };
  const r = await post("/api/goal", { end: { north: p.north + ui.origin.north, east: p.east + ui.origin.east, depth } });
  if (r && r.ok) { map.setEnd(ui.pendingEnd); ui.endDepth = depth; }
  map.propose(null);
});

// ------------------------------------------------------------------ toolbar
$("btn-follow").addEventListener("click", () => map.setFollow(!map.follow));
$("btn-fit").addEventListener("click", () => map.fitAll());
$("btn-zoom-in").addEventListener("click", () => map.zoom(1 / 1.4));
$("btn-zoom-out").addEventListener("click", () => map.zoom(1.4));
window.addEventListener("resize", () => map.apply());

// ------------------------------------------------------------------ manual driving: keys, gamepad, keep-alive
function typing(ev) { return ["INPUT", "TEXTAREA", "SELECT"].includes(ev.target.tagName); }
window.addEventListener("keydown", (ev) => {
  if (typing(ev)) return;
  const k = ev.key.toLowerCase();
  if (KEYS[k]) { ui.keys.add(k); if (ui.manualHeld) ev.preventDefault(); }
});
window.addEventListener("keyup", (ev) => { ui.keys.delete(ev.key.toLowerCase()); });
window.addEventListener("blur", () => ui.keys.clear());

function currentCommand() {
  const cmd = { surge: 0, sway: 0, heave: 0, yaw_rate: 0 };
  for (const k of ui.keys) { const [axis, sign] = KEYS[k]; cmd[axis] += sign * SPEED[axis]; }
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const gp of pads) {
    if (!gp || !gp.connected) continue;
    const dz = (v) => (Math.abs(v) < 0.12 ? 0 : v);
    const [lx, ly, rx, ry] = [dz(gp.axes[0] || 0), dz(gp.axes[1] || 0), dz(gp.axes[2] || 0), dz(gp.axes[3] || 0)];
    if (lx || ly || rx || ry) {
      cmd.surge = -ly * 0.5; cmd.sway = lx * 0.5; cmd.yaw_rate = rx * 0.3; cmd.heave = ry * 0.3;
    }
    break;
  }
  return cmd;
}

setInterval(() => { // 10 Hz: the keep-alive of the dead-man, with the command in force
  if (!ui.manualHeld) return;
  const cmd = currentCommand();
  $("manual-cmd").textContent = Object.entries(cmd).filter(([, v]) => v).map(([k, v]) => `${k} ${v.toFixed(2)}`).join(", ") || "0";
  send({ type: "drive", cmd, sent_ms: Date.now() });
}, 100);

// ------------------------------------------------------------------ replay
function onReplay(r) {
  $("rp-time").textContent = `${fmt(r.t_s, 1)} / ${fmt(r.t_end_s, 1)} s`;
  $("rp-play").textContent = r.playing ? "❚❚" : "▶";
  if (!ui.scrubbing) $("rp-scrub").value = String(Math.round((1000 * (r.t_s - r.t0_s)) / Math.max(1e-6, r.t_end_s - r.t0_s)));
  ui.replayInfo = r;
}
$("rp-play").addEventListener("click", () => send({ type: ui.replayInfo && ui.replayInfo.playing ? "pause" : "play" }));
$("rp-scrub").addEventListener("input", () => { ui.scrubbing = true; });
$("rp-scrub").addEventListener("change", () => {
  ui.scrubbing = false;
  const r = ui.replayInfo;
  if (!r) return;
  const t = r.t0_s + (Number($("rp-scrub").value) / 1000) * (r.t_end_s - r.t0_s);
  send({ type: "seek", t_s: t });
});
$("rp-speed").addEventListener("change", () => send({ type: "speed", x: Number($("rp-speed").value) }));

connect();

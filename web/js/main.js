// OCU page bootstrap: the start screen (create or join a session), then the console wiring the
// connection, map, camera, teleop, alerts and panels together.

import { Alerts } from "./alerts.js";
import { CameraView } from "./camera.js";
import { Connection } from "./connection.js";
import { DEFAULT_LAYERS, MapView } from "./mapview.js";
import { StatusPanel, TaskPanel, WhyPanel } from "./panels.js";
import { Teleop } from "./teleop.js";
import { TlxDialog } from "./tlx.js";
import { IntentOverlay } from "./intent.js";
import { NegotiationTiles, OperatorStateSender, renderOperatorState } from "./negotiation.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
// An observer page, or one embedded in another page (the experimenter console's watch view),
// never takes the keyboard focus: the person at that screen is typing elsewhere.
const PASSIVE_FOCUS = window.top !== window.self || params.get("role") === "observer";
const LAYERS_KEY = "ocu-sim.layers";
const SERVER_LAYERS = ["costmap", "particles"];  // layers whose data the server streams

const ui = {
  conn: null,
  role: "observer",
  loa: null,
  hello: null,
  state: null,
  sessionId: null,
  arenaName: null,
};
window.__ocu = ui;  // for the experimenter's console and the browser tests

// ------------------------------------------------------------------ start screen
async function loadStartScreen() {
  const sessionSel = $("start-session");
  const arenaSel = $("start-arena");
  const wanted = params.get("session");
  try {
    const [arenas, sessions] = await Promise.all([
      fetch("/api/arenas").then((r) => r.json()),
      fetch("/api/sessions").then((r) => r.json()),
    ]);
    arenaSel.replaceChildren(...arenas.map((a) => new Option(
      a.description ? `${a.name} — ${a.description.slice(0, 60)}` : a.name, a.name)));
    const opts = sessions.map((s) => new Option(
      `${s.id} · ${s.arena} · ${s.mode} · ${s.clients} client(s)${s.driver_connected ? " · driver present" : ""}`,
      s.id));
    if (wanted && !sessions.some((s) => s.id === wanted)) opts.unshift(new Option(wanted, wanted));
    if (opts.length) sessionSel.replaceChildren(...opts);
    sessionSel.value = wanted || (sessions.some((s) => s.id === "default") ? "default"
      : (sessions[0] && sessions[0].id) || "default");
  } catch (err) {
    $("start-error").textContent = `server not reachable: ${err}`;
  }
  if (params.get("participant")) $("start-participant").value = params.get("participant");
  if (params.get("role") === "observer") $("start-observer").checked = true;
  $("start-form").addEventListener("submit", (e) => { e.preventDefault(); join(sessionSel.value); });
  $("join-btn").addEventListener("click", () => join(sessionSel.value));
  $("create-btn").addEventListener("click", create);
  // ?join=1 (links of the experimenter console): join the given session at once.
  if (params.get("join") === "1" && wanted) join(wanted);
}

async function create() {
  $("start-error").textContent = "";
  alerts.unlock();
  try {
    const r = await fetch("/api/sessions", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ arena: $("start-arena").value, mode: $("start-mode").value,
        switcher: $("start-switcher") ? $("start-switcher").value : undefined }),
    });
    const body = await r.json();
    if (!r.ok) throw new Error(body.detail ? JSON.stringify(body.detail) : r.statusText);
    join(body.id);
  } catch (err) {
    $("start-error").textContent = `could not create the session: ${err.message || err}`;
  }
}

function join(sessionId) {
  alerts.unlock();  // the start click is the user gesture that allows sound
  const participant = $("start-participant").value.trim();
  const observer = $("start-observer").checked;
  ui.sessionId = sessionId;
  const q = new URLSearchParams({ session: sessionId });
  if (participant) q.set("participant", participant);
  history.replaceState(null, "", `?${q}`);
  $("participant-label").hidden = !participant;
  $("participant-label").textContent = participant ? `participant ${participant}` : "";
  $("start").hidden = true;
  $("app").hidden = false;
  if (!PASSIVE_FOCUS && !observer) $("map").focus({ preventScroll: true });
  ui.conn = new Connection(sessionId, {
    observer,
    onMessage,
    onStatus: setConnState,
    onLatency: (ms) => { $("latency").textContent = `${Math.round(ms)} ms`; },
  });
  ui.conn.connect();
  camera.start(sessionId);
}

// ------------------------------------------------------------------ console
const alerts = new Alerts($("toasts"), { banner: $("loa-banner"), announcer: $("sr-alert") });
const statusPanel = new StatusPanel();
const whyPanel = new WhyPanel();
const taskPanel = new TaskPanel((answer) => command({ type: "task_answer", answer }));
const map = new MapView($("map"), {
  onGoal: (x, y, theta) => {
    // No toast here: the server's answer (goal_status or an error) is the goal's one outcome.
    command({ type: "goal", x: r4(x), y: r4(y), theta: r4(theta) });
  },
  onPoseEstimate: (x, y, theta) => {
    command({ type: "pose_estimate", x: r4(x), y: r4(y), theta: r4(theta) });
  },
  onToolChange: (tool) => {
    $("btn-pose").setAttribute("aria-pressed", String(tool === "pose"));
    $("map-hint").textContent = tool === "pose"
      ? "2D Pose Estimate: drag where the robot really is, towards its heading · Esc cancels"
      : "drag to set a goal · right-drag to pan · Enter: keyboard goal";
    $("map").classList.toggle("pose-tool", tool === "pose");
  },
  onFollowChange: (on) => $("btn-follow").setAttribute("aria-pressed", String(on)),
});
const camera = new CameraView($("camera"), $("camera-off"), $("camera-state"), $("map"),
  { grabFocus: () => !PASSIVE_FOCUS && ui.role === "driver" });
const teleop = new Teleop({
  send: (v, w) => {
    if (ui.role === "driver" && ui.conn) ui.conn.send({ type: "teleop", v, w });
  },
  onLoa: (loa) => requestLoa(loa),
  onSource: (src) => { $("st-input").textContent = src; updateDriveHint(); },
  onPads: (pads) => { ui.pads = pads; updateDriveHint(); },
});
ui.map = map;
ui.teleop = teleop;
ui.alerts = alerts;
ui.task = taskPanel;
const tlx = new TlxDialog();
ui.tlx = tlx;
// Switcher plugins (docs/switchers.md): negotiation tiles, intent on the map, operator state.
const negotiation = new NegotiationTiles(document.querySelector(".loa-panel"), {
  answer: (a) => command({ type: "negotiation", answer: a }),
});
const intent = new IntentOverlay(map);
const opstateChip = document.createElement("div");
opstateChip.className = "opstate-chip small";
opstateChip.id = "st-opstate";
opstateChip.hidden = true;
// The chip shares the route line (keeps the why panel above the fold on desktops).
const routeRow = document.createElement("div");
routeRow.className = "route-row";
$("st-route").before(routeRow);
routeRow.append($("st-route"), opstateChip);
new OperatorStateSender({
  taskPanel: $("task"),
  send: (m) => ui.role === "driver" && ui.conn && ui.conn.state === "open" && ui.conn.send(m) !== null,
});
ui.negotiation = negotiation;
ui.intent = intent;

function r4(x) { return Math.round(x * 1e4) / 1e4; }

/** Send a driver command; observers are told to take over first. */
function command(obj) {
  if (!ui.conn || ui.conn.state !== "open") {
    alerts.toast({ title: "Not connected", body: "the command was not sent", kind: "error", ms: 2500 });
    return false;
  }
  if (ui.role !== "driver") {
    alerts.toast({ title: "You are observing", body: "press “Take over” to drive", kind: "warning", ms: 3000 });
    return false;
  }
  return ui.conn.send(obj) !== null;
}

function requestLoa(loa) {
  // STOP also forgets held keys so nothing resumes after it. An emergency stop is everyone's:
  // observers may send it too (the server accepts STOP from any client; it latches).
  if (loa === "stop") {
    teleop.releaseAll();
    if (ui.role !== "driver" && ui.conn && ui.conn.state === "open") {
      ui.conn.send({ type: "loa", loa });
      return;
    }
  }
  command({ type: "loa", loa });
}

for (const b of document.querySelectorAll("[data-loa]")) {
  if (b.tagName !== "BUTTON") continue;
  b.addEventListener("click", () => { requestLoa(b.dataset.loa); b.blur(); });
}
$("takeover-btn").addEventListener("click", (e) => {
  if (ui.conn && !ui.conn.takeOver()) {
    alerts.toast({ title: "Taking over when connected", body: "the request is sent as soon as the connection is open", ms: 3000 });
  }
  e.target.blur();
});
$("btn-follow").addEventListener("click", (e) => { map.setFollow(!map.follow); e.target.blur(); });
$("btn-fit").addEventListener("click", (e) => { map.setFollow(false); map.fit(); e.target.blur(); });
$("btn-zoom-in").addEventListener("click", (e) => { map.zoom(1.4); e.target.blur(); });
$("btn-zoom-out").addEventListener("click", (e) => { map.zoom(1 / 1.4); e.target.blur(); });
$("btn-cancel-goal").addEventListener("click", (e) => { command({ type: "cancel_goal" }); e.target.blur(); });
$("btn-pose").addEventListener("click", (e) => {
  map.setTool(map.tool === "pose" ? "goal" : "pose");
  e.target.blur();
  $("map").focus({ preventScroll: true });
});
window.addEventListener("keydown", (e) => {
  if (e.repeat || e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
  if (e.code === "KeyF") map.setFollow(!map.follow);
  else if (e.code === "KeyP") map.setTool(map.tool === "pose" ? "goal" : "pose");
  else if (e.code === "Escape" && map.tool === "pose") map.setTool("goal");
});

// ------------------------------------------------------------------ layers (persisted)
function loadLayers() {
  try {
    const saved = JSON.parse(localStorage.getItem(LAYERS_KEY) || "{}");
    const out = { ...DEFAULT_LAYERS };
    for (const k of Object.keys(DEFAULT_LAYERS)) if (typeof saved[k] === "boolean") out[k] = saved[k];
    return out;
  } catch {
    return { ...DEFAULT_LAYERS };
  }
}

function sendLayers() {
  // A view subscription (allowed for observers): not a driver command.
  if (!ui.conn) return;
  ui.conn._raw({ type: "layers", layers: SERVER_LAYERS.filter((k) => ui.layers[k]) });
}

ui.layers = loadLayers();
map.setLayers(ui.layers);
for (const box of document.querySelectorAll("#layers-menu input[data-layer]")) {
  box.checked = ui.layers[box.dataset.layer];
  box.addEventListener("change", () => {
    ui.layers = { ...ui.layers, [box.dataset.layer]: box.checked };
    try { localStorage.setItem(LAYERS_KEY, JSON.stringify(ui.layers)); } catch { /* private mode */ }
    map.setLayers(ui.layers);
    if (SERVER_LAYERS.includes(box.dataset.layer)) sendLayers();
  });
}
$("btn-layers").addEventListener("click", () => {
  const menu = $("layers-menu");
  menu.hidden = !menu.hidden;
  $("btn-layers").setAttribute("aria-expanded", String(!menu.hidden));
});

const CONN_WORDS = { open: "connected", connecting: "connecting", reconnecting: "connection lost, reconnecting",
  closed: "disconnected", stale: "no data from the robot" };
let lastAnnouncedConn = null;

/** Say a connection change once (polite live region). */
function announceConn(state, detail) {
  if (state === lastAnnouncedConn) return;
  lastAnnouncedConn = state;
  $("sr-status").textContent = `Connection: ${CONN_WORDS[state] || state}${detail ? ` (${detail})` : ""}`;
}

let everOpen = false;
function setConnState(state, detail) {
  $("conn").dataset.state = state;
  $("conn-text").textContent = detail ? `${state}: ${detail}` : state;
  announceConn(state, detail);
  if (state !== "open") { teleop.releaseAll(); camera.setLink(false); }
  if (state === "open") {
    // A reconnect (e.g. after a server restart): the camera server may be a new one.
    if (everOpen && ui.sessionId) camera.start(ui.sessionId);
    everOpen = true;
  }
}

function setRole(role) {
  ui.role = role;
  $("role").dataset.role = role;
  $("role-text").textContent = role;
  document.body.dataset.role = role;
  teleop.enabled = role === "driver";
}

function updateDriveHint() {
  const hint = $("drive-hint");
  const driving = teleop.source !== "—";
  const badPads = (ui.pads && ui.pads.unsupported) || [];
  if (badPads.length) {
    hint.textContent = `Gamepad “${badPads[0]}” is not supported: the browser gives it no `
      + "standard button mapping, so it is ignored. Use a pad the browser maps as standard "
      + "(most Xbox/PlayStation pads over USB), or remap it (e.g. Steam Input / SDL).";
    hint.hidden = false;
    hint.dataset.kind = "gamepad";
    return;
  }
  delete hint.dataset.kind;
  if (driving && ui.loa && ui.loa !== "teleoperation" && ui.loa !== "shared") {
    hint.textContent = `Drive input ignored: the LOA is ${ui.loa}. Press 1 (gamepad Y) for teleoperation.`;
    hint.hidden = false;
  } else if (driving && ui.role !== "driver") {
    hint.textContent = "Drive input ignored: you are observing. Take over to drive.";
    hint.hidden = false;
  } else {
    hint.hidden = true;
  }
}

// The protocol major version this page speaks (docs/protocol.md); another one is refused.
const PROTOCOL_MAJOR = 1;

function protocolMajor(v) {
  const major = Number.parseInt(String(v).split(".")[0], 10);
  return Number.isNaN(major) ? -1 : major;
}

async function onHello(m) {
  const reconnect = ui.hello !== null;
  if (protocolMajor(m.protocol) !== PROTOCOL_MAJOR) {
    const text = `This server speaks OCU protocol ${m.protocol}; this page speaks protocol ` +
      `${PROTOCOL_MAJOR}. Reload the page (or update the server).`;
    if (ui.conn) ui.conn.close();
    ui.incompatible = text;
    $("conn").dataset.state = "closed";
    $("conn-text").textContent = "incompatible server";
    alerts.toast({ title: "Incompatible server", body: text, kind: "error", ms: 600000 });
    return;
  }
  ui.hello = m;
  if (reconnect) map.clearTrail();  // the robot may be somewhere else now (a restart)
  sendLayers();
  setRole(m.role);
  teleop.setLimits(m.limits);
  $("session-label").textContent = `session ${m.session} · arena ${m.arena.name} · ${m.mode.toUpperCase()} · switcher ${m.switcher}`;
  statusPanel.setRoute(m.arena.route);
  const whyTitle = document.querySelector("#why .panel-title");
  if (whyTitle && whyTitle.firstChild) whyTitle.firstChild.textContent = `Why — ${SWITCHER_TITLES[m.switcher] || m.switcher} switcher `;
  if (ui.arenaName !== m.arena.name) {
    ui.arenaName = m.arena.name;
    map.clearTrail();
    await map.setMap(m.arena.map, m.arena.waypoints);
  }
  if (m.state) onState(m.state);
}

// A silent link (no state frame for a while) is shown, not hidden: weak comms, a stalled server.
const STALE_MS = 1000;
let lastStateAt = 0;
setInterval(() => {
  const conn = $("conn");
  if (!ui.conn || ui.conn.state !== "open" || !lastStateAt) return;
  const age = performance.now() - lastStateAt;
  if (age > STALE_MS) {
    conn.dataset.state = "stale";
    $("conn-text").textContent = `no data for ${(age / 1000).toFixed(1)} s`;
    announceConn("stale", "");
    camera.setLink(false);
  } else {
    if (conn.dataset.state === "stale") {
      conn.dataset.state = "open";
      $("conn-text").textContent = "open";
      announceConn("open", "");
    }
    camera.setLink(true);
  }
}, 250);

function onState(s) {
  lastStateAt = performance.now();
  ui.state = s;
  ui.loa = s.loa;
  map.setState(s);
  statusPanel.update(s);
  whyPanel.update(s);
  negotiation.update(s);
  intent.update(s);
  renderOperatorState(opstateChip, s);
  updateHud(s);
  updateDriveHint();
}

const SWITCHER_TITLES = { fuzzy: "EMICS", threshold: "threshold", ca: "CA-aware MI",
  hier: "HierEMICS", nemics: "NEMICS", none: "no" };

/** The camera overlay: LOA, speed (m/s) and heading (deg, map frame, CCW from +x). */
function updateHud(s) {
  const loa = $("hud-loa");
  if (loa.dataset.loa !== s.loa) {
    loa.dataset.loa = s.loa;
    loa.textContent = s.loa === "stop" ? "STOPPED" : s.loa;
  }
  $("hud-speed").textContent = `${s.velocity.v.toFixed(2)} m/s`;
  const deg = ((s.pose.theta * 180 / Math.PI) % 360 + 360) % 360;
  $("hud-heading").textContent = `${deg.toFixed(0)}°`;
  if (s.scan) $("hud-front").textContent = frontRange(s.scan);
}

/** Nearest laser return within ±10° of straight ahead (m), or "clear". */
function frontRange(scan) {
  let best = Infinity;
  const maxCm = scan.range_max * 100;
  scan.ranges.forEach((cm, i) => {
    const a = scan.angle_min + i * scan.angle_increment;
    if (Math.abs(a) <= 0.1745 && cm > 0 && cm < maxCm) best = Math.min(best, cm / 100);
  });
  return Number.isFinite(best) ? `${best.toFixed(2)} m` : "clear";
}

// One outcome toast per goal: the server numbers goals (goal_id) and reports each status once.
const GOAL_OUTCOMES = { succeeded: "info", aborted: "warning", rejected: "warning", cancelled: "info" };
const goalOutcomesShown = new Set();
function goalOutcome(m) {
  if (!(m.status in GOAL_OUTCOMES)) return;
  const key = m.goal_id != null ? `id:${m.goal_id}` : `t:${m.t}:${m.status}`;
  if (goalOutcomesShown.has(key)) return;
  goalOutcomesShown.add(key);
  alerts.toast({ title: `Goal ${m.status}`, body: (m.details && m.details.reason) || "",
    kind: GOAL_OUTCOMES[m.status], ms: 4000 });
}

const ERROR_TITLES = {
  loa_refused: "LOA change refused",
  not_driver: "You are observing",
  out_of_map: "Outside the map",
  pose_estimate_refused: "Pose estimate refused",
  rate_limited: "Too many messages",
};

function onMessage(m) {
  switch (m.type) {
    case "hello": onHello(m); break;
    case "state": onState(m); break;
    case "role": {
      const was = ui.role;
      setRole(m.role);
      if (m.reason === "left" && m.role === "observer") {
        alerts.toast({ title: "The driver left", body: "take over to drive (STOP works for everyone)",
          kind: "warning", ms: 8000 });
      } else if (m.reason === "joined" && m.role === "observer") {
        alerts.toast({ title: "A driver joined", body: "you are observing", kind: "info", ms: 4000 });
      } else if (m.role !== was || m.role === "driver") {
        alerts.toast({ title: m.role === "driver" ? "You are the driver" : "Another operator took over",
          body: m.role === "driver" ? "keyboard, gamepad and map goals are live" : "you are now observing",
          kind: m.role === "driver" ? "info" : "warning" });
      }
      break;
    }
    case "loa_changed":
      alerts.loaChanged(m);
      whyPanel.loaChanged(m);
      break;
    case "alert": alerts.alert(m); break;
    case "goal_status": goalOutcome(m); break;
    case "layers": map.setLayerData(m); break;
    case "collision":
      alerts.toast({ title: "Collision", body: `total ${m.count ?? "?"}`, kind: "error", ms: 3000 });
      break;
    case "task_prompt":
      if (m.prompt && m.prompt.kind === "tlx") {
        taskPanel.hide();  // the trial is over: no secondary task stays open
        // The questionnaire is the participant's (the driver); observers are only told.
        if (ui.role === "driver") { teleop.releaseAll(); tlx.show(m.prompt); }
        else alerts.toast({ title: "Trial ended", body: "the participant fills in the NASA-TLX", ms: 6000 });
      } else {
        taskPanel.show(m.prompt);
      }
      break;
    case "event":
      if (m.name === "trial_end") taskPanel.hide();
      if (m.name === "pose_estimate") {
        alerts.toast({ title: "Pose estimate set",
          body: `localisation re-initialised at x ${m.data.x.toFixed(2)} y ${m.data.y.toFixed(2)}`,
          ms: 3000 });
      }
      if (m.name === "negotiation" && m.data && m.data.phase === "started" && m.data.initiator === "emics") {
        alerts.toast({ title: "The robot offers a change", body: `to ${m.data.ai_offer} — Enter accepts, Backspace refuses`, ms: 4000 });
      }
      if (m.name === "task_answer_refused") {
        alerts.toast({ title: "Answer not accepted", body: (m.data && m.data.reason) || "",
          kind: "warning", ms: 4000 });
      }
      break;
    case "error":
      if (m.code === "clamped") break;
      if (m.code === "session_closed" || m.code === "session_failed") {
        alerts.toast({ title: "Session ended", body: m.message, kind: "error", ms: 30000 });
        break;
      }
      alerts.toast({ title: ERROR_TITLES[m.code] || `Error: ${m.code}`, body: m.message,
        kind: m.severity === "warning" ? "warning" : "error", ms: 4000 });
      break;
    default: break;
  }
}

loadStartScreen();

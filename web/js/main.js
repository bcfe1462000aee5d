// OCU page bootstrap: the start screen (create or join a session), then the console wiring the
// connection, map, camera, teleop, alerts and panels together.

import { Alerts } from "./alerts.js";
import { CameraView } from "./camera.js";
import { Connection } from "./connection.js";
import { MapView } from "./mapview.js";
import { StatusPanel, TaskPanel, WhyPanel } from "./panels.js";
import { Teleop } from "./teleop.js";
import { TlxDialog } from "./tlx.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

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
      body: JSON.stringify({ arena: $("start-arena").value, mode: $("start-mode").value }),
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
  $("map").focus({ preventScroll: true });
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
const alerts = new Alerts($("toasts"));
const statusPanel = new StatusPanel();
const whyPanel = new WhyPanel();
const taskPanel = new TaskPanel((answer) => command({ type: "task_answer", answer }));
const map = new MapView($("map"), {
  onGoal: (x, y, theta) => {
    if (command({ type: "goal", x: r4(x), y: r4(y), theta: r4(theta) })) {
      alerts.toast({ title: "Goal sent", body: `x ${x.toFixed(2)}  y ${y.toFixed(2)}  heading ${(theta * 180 / Math.PI).toFixed(0)}°`, ms: 2500 });
    }
  },
  onFollowChange: (on) => $("btn-follow").setAttribute("aria-pressed", String(on)),
});
const camera = new CameraView($("camera"), $("camera-off"), $("camera-state"), $("map"));
const teleop = new Teleop({
  send: (v, w) => {
    if (ui.role === "driver" && ui.conn) ui.conn.send({ type: "teleop", v, w });
  },
  onLoa: (loa) => requestLoa(loa),
  onSource: (src) => { $("st-input").textContent = src; updateDriveHint(); },
});
ui.map = map;
ui.teleop = teleop;
ui.alerts = alerts;
ui.task = taskPanel;
const tlx = new TlxDialog();
ui.tlx = tlx;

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
$("takeover-btn").addEventListener("click", (e) => { if (ui.conn) ui.conn.takeOver(); e.target.blur(); });
$("btn-follow").addEventListener("click", (e) => { map.setFollow(!map.follow); e.target.blur(); });
$("btn-fit").addEventListener("click", (e) => { map.setFollow(false); map.fit(); e.target.blur(); });
$("btn-zoom-in").addEventListener("click", (e) => { map.zoom(1.4); e.target.blur(); });
$("btn-zoom-out").addEventListener("click", (e) => { map.zoom(1 / 1.4); e.target.blur(); });
$("btn-cancel-goal").addEventListener("click", (e) => { command({ type: "cancel_goal" }); e.target.blur(); });
window.addEventListener("keydown", (e) => {
  if (e.code === "KeyF" && !e.repeat && !(e.target instanceof HTMLInputElement)) map.setFollow(!map.follow);
});

function setConnState(state, detail) {
  $("conn").dataset.state = state;
  $("conn-text").textContent = detail ? `${state}: ${detail}` : state;
  if (state !== "open") teleop.releaseAll();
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
  if (driving && ui.loa && ui.loa !== "teleoperation") {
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
  setRole(m.role);
  teleop.setLimits(m.limits);
  $("session-label").textContent = `session ${m.session} · arena ${m.arena.name} · ${m.mode.toUpperCase()} · switcher ${m.switcher}`;
  statusPanel.setRoute(m.arena.route);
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
  } else if (conn.dataset.state === "stale") {
    conn.dataset.state = "open";
    $("conn-text").textContent = "open";
  }
}, 250);

function onState(s) {
  lastStateAt = performance.now();
  ui.state = s;
  ui.loa = s.loa;
  map.setState(s);
  statusPanel.update(s);
  whyPanel.update(s);
  updateDriveHint();
}

const ERROR_TITLES = {
  loa_refused: "LOA change refused",
  not_driver: "You are observing",
  out_of_map: "Goal outside the map",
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
    case "goal_status":
      if (["succeeded", "aborted", "rejected"].includes(m.status)) {
        alerts.toast({ title: `Goal ${m.status}`, body: (m.details && m.details.reason) || "",
          kind: m.status === "succeeded" ? "info" : "warning", ms: 4000 });
      }
      break;
    case "collision":
      alerts.toast({ title: "Collision", body: `total ${m.count ?? "?"}`, kind: "error", ms: 3000 });
      break;
    case "task_prompt":
      if (m.prompt && m.prompt.kind === "tlx") {
        // The questionnaire is the participant's (the driver); observers are only told.
        if (ui.role === "driver") { teleop.releaseAll(); tlx.show(m.prompt); }
        else alerts.toast({ title: "Trial ended", body: "the participant fills in the NASA-TLX", ms: 6000 });
      } else {
        taskPanel.show(m.prompt);
      }
      break;
    case "event":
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

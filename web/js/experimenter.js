// Experimenter console: register participants, start/abort their trials in the assigned order,
// watch the live session (the OCU page in observer role) and mark or trigger events like the
// original experimenter pad. Talks to /api/experiment/... with the bearer token (kept in this
// tab's sessionStorage only).

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "ocu-sim.experimenter-token";
const ui = { study: null, status: null, liveTrial: null, liveSession: null, liveCode: null };
window.__console = ui;  // for the browser tests

class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

async function api(method, path, body) {
  const token = sessionStorage.getItem(TOKEN_KEY) || "";
  const r = await fetch(`/api/experiment${path}`, {
    method,
    headers: { Authorization: `Bearer ${token}`,
      ...(body !== undefined ? { "Content-Type": "application/json" } : {}) },
    body: body !== undefined ? JSON.stringify(body) : undefined,
  });
  if (r.status === 204) return null;
  const data = await r.json().catch(() => ({}));
  if (!r.ok) {
    const msg = data.message || (typeof data.detail === "string" ? data.detail
      : JSON.stringify(data.detail || r.statusText));
    throw new ApiError(r.status, data.code || String(r.status), msg);
  }
  return data;
}

function log(text, kind = "") {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (kind) li.className = kind;
  $("log").prepend(li);
}

function showError(err) {
  $("console-error").textContent = err ? `${err.code ? `${err.code}: ` : ""}${err.message || err}` : "";
  if (err) log(`error: ${err.message || err}`, "error");
  if (err && err.status === 401) logout("the token was refused");
}

// ------------------------------------------------------------------ token
async function login(e) {
  if (e) e.preventDefault();
  const t = $("token").value.trim();
  if (t) sessionStorage.setItem(TOKEN_KEY, t);
  $("login-error").textContent = "";
  try {
    const studies = await api("GET", "/studies");
    $("login").hidden = true;
    $("console").hidden = false;
    setStudies(studies);
  } catch (err) {
    sessionStorage.removeItem(TOKEN_KEY);
    $("login-error").textContent = err.status === 401 ? "wrong token" : `${err.message || err}`;
  }
}

function logout(reason) {
  sessionStorage.removeItem(TOKEN_KEY);
  $("console").hidden = true;
  $("login").hidden = false;
  $("login-error").textContent = reason || "";
}

// ------------------------------------------------------------------ study
function setStudies(studies) {
  const sel = $("study");
  sel.replaceChildren(...studies.map((s) => new Option(s.name, s.name)));
  if (!studies.length) {
    $("study-info").textContent = "no study yet: ocu-sim study create FILE.yaml";
    return;
  }
  const keep = studies.some((s) => s.name === ui.study) ? ui.study : studies[0].name;
  sel.value = keep;
  selectStudy(keep);
}

async function selectStudy(name) {
  ui.study = name;
  await refresh();
}

async function refresh() {
  if (!ui.study) return;
  try {
    const st = await api("GET", `/studies/${encodeURIComponent(ui.study)}`);
    ui.status = st;
    $("study-info").textContent = `${st.design.replaceAll("_", " ")} · conditions ${st.conditions.join(", ")}`;
    const live = Object.entries(st.live || {});
    if (live.length) {
      const [tid, sid] = live[0];
      const p = st.participants.find((x) => x.trials.some((t) => String(t.id) === tid));
      setLive(Number(tid), sid, p ? p.code : null);
    } else if (ui.liveTrial !== null) {
      log(`trial ${ui.liveTrial} is no longer running`);
      setLive(null, null, null);
    }
    renderParticipants(st);
  } catch (err) { showError(err); }
}

function renderParticipants(st) {
  const rows = st.participants.map((p) => {
    const tr = document.createElement("tr");
    tr.dataset.code = p.code;
    const code = document.createElement("td");
    code.textContent = p.code;
    const order = document.createElement("td");
    const chips = document.createElement("div");
    chips.className = "order";
    for (const t of p.trials) {
      const c = document.createElement("span");
      c.className = "chip";
      if (p.next_trial && p.next_trial.id === t.id) c.classList.add("next");
      c.dataset.status = t.status;
      const extra = t.attempt > 1 ? ` #${t.attempt}` : "";
      const passed = t.kind === "training" && t.passed !== null ? (t.passed ? " ✓" : " ✗") : "";
      c.textContent = `${t.condition}${extra}: ${t.status}${passed}`;
      c.title = `trial ${t.id}${t.end_reason ? ` · ${t.end_reason}` : ""}`;
      chips.append(c);
      if (t.status === "aborted" || t.status === "incomplete") {
        const again = p.trials.some((x) => x.order_index === t.order_index && x.attempt > t.attempt);
        if (!again) {
          const b = document.createElement("button");
          b.type = "button";
          b.className = "btn small";
          b.textContent = "retry";
          b.addEventListener("click", () => retry(t.id));
          chips.append(b);
        }
      }
    }
    order.append(chips);
    const act = document.createElement("td");
    const b = document.createElement("button");
    b.type = "button";
    b.className = "btn small primary";
    b.dataset.action = "start";
    b.disabled = !p.next_trial || ui.liveTrial !== null;
    const running = p.trials.find((t) => t.status === "running");
    // An aborted/incomplete trial without a later attempt still needs a retry: not "done".
    const needsRetry = p.trials.filter((t) => (t.status === "aborted" || t.status === "incomplete")
      && !p.trials.some((x) => x.order_index === t.order_index && x.attempt > t.attempt));
    b.textContent = p.next_trial ? `Start ${p.next_trial.condition}`
      : running ? `${running.condition} running`
        : needsRetry.length ? `retry pending (${needsRetry.map((t) => t.condition).join(", ")})`
          : "done";
    b.dataset.state = p.next_trial ? "next" : running ? "running" : needsRetry.length ? "retry" : "done";
    b.addEventListener("click", () => start(p.code));
    act.append(b);
    tr.append(code, order, act);
    return tr;
  });
  $("participants").replaceChildren(...rows);
}

async function register(e) {
  e.preventDefault();
  const code = $("code").value.trim();
  showError(null);
  try {
    const p = await api("POST", `/studies/${encodeURIComponent(ui.study)}/participants`, { code });
    log(`registered ${p.code}: ${p.trials.map((t) => t.condition).join(" → ")}`);
    $("code").value = "";
    await refresh();
  } catch (err) { showError(err); }
}

async function start(code) {
  showError(null);
  try {
    const r = await api("POST", `/studies/${encodeURIComponent(ui.study)}/participants/${encodeURIComponent(code)}/start`, {});
    log(`started trial ${r.trial.id} (${r.trial.condition}) of ${code} as session ${r.session}`);
    setLive(r.trial.id, r.session, code);
    await refresh();
  } catch (err) { showError(err); }
}

async function retry(trialId) {
  try {
    const t = await api("POST", `/trials/${trialId}/retry`);
    log(`planned attempt ${t.attempt} of ${t.condition}`);
    await refresh();
  } catch (err) { showError(err); }
}

// ------------------------------------------------------------------ live trial
function setLive(trialId, sessionId, code) {
  const changed = ui.liveSession !== sessionId;
  ui.liveTrial = trialId;
  ui.liveSession = sessionId;
  ui.liveCode = code;
  $("live-panel").hidden = trialId === null;
  const frame = $("watch");
  if (trialId === null) {
    $("watch-label").textContent = "no trial running";
    frame.hidden = true;
    frame.removeAttribute("src");
    return;
  }
  $("live-label").textContent = `trial ${trialId} · ${code || "?"} · session ${sessionId}`;
  const q = new URLSearchParams({ session: sessionId, join: "1" });
  if (code) q.set("participant", code);
  $("ocu-link").href = `/?${q}`;
  $("watch-label").textContent = `session ${sessionId} (observer)`;
  if (changed) {
    q.set("role", "observer");
    frame.src = `/?${q}`;
    frame.hidden = false;
  }
}

async function liveCall(path, body, what) {
  if (ui.liveTrial === null) return;
  showError(null);
  try {
    await api("POST", `/trials/${ui.liveTrial}${path}`, body);
    log(what);
  } catch (err) { showError(err); await refresh(); }
}

function wire() {
  $("login-form").addEventListener("submit", login);
  $("logout-btn").addEventListener("click", () => logout(""));
  $("refresh-btn").addEventListener("click", refresh);
  $("study").addEventListener("change", (e) => selectStudy(e.target.value));
  $("register-form").addEventListener("submit", register);
  for (const b of document.querySelectorAll("[data-mark]")) {
    b.addEventListener("click", () => liveCall("/mark", { label: b.dataset.mark },
      `mark ${b.dataset.mark}`));
  }
  $("note-btn").addEventListener("click", () => {
    const note = $("note").value.trim();
    if (note) liveCall("/mark", { label: "note", note }, `note: ${note}`).then(() => { $("note").value = ""; });
  });
  $("noise-btn").addEventListener("click", () => liveCall("/trigger",
    { kind: "noise", duration_s: 10 }, "laser noise for 10 s"));
  $("task-btn").addEventListener("click", () => liveCall("/trigger",
    { kind: "task", task: "mental_rotation" }, "mental rotation task triggered"));
  $("abort-btn").addEventListener("click", async () => {
    if (ui.liveTrial === null) return;
    if (!window.confirm(`Abort trial ${ui.liveTrial}? It can be retried later.`)) return;
    await liveCall("/abort", { reason: "aborted by the experimenter" }, `aborted trial ${ui.liveTrial}`);
    setLive(null, null, null);
    await refresh();
  });
  // A trial ends by itself (route completed / time limit): poll the status calmly.
  setInterval(() => { if (!$("console").hidden) refresh(); }, 3000);
}

wire();
if (sessionStorage.getItem(TOKEN_KEY)) login();

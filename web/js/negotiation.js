// NEMICS negotiation tiles (FOLLOWUPS.md section 5): two tiles "Teleoperation" / "Autonomy" and a
// deadline bar that shrinks as time runs out. Colours as the original status publisher: black =
// disabled, grey = enabled, orange = the operator's offer, blue = the AI's offer, green = agreed
// (3 s). Answers: keyboard Enter = accept, Backspace = refuse; gamepad B (button 1) = refuse;
// pressing an LOA button (1/2, gamepad Y/A) is an offer of that LOA (accept = the offered one).
// Also the operator-state sender: focus / visibility / time since the last input, for the
// cognitive-availability switchers (the stand-in for the original's head-pose camera).

const TILES = [["teleoperation", "Teleoperation"], ["autonomy", "Autonomy"]];
const SEND_EVERY_MS = 1000;

export class NegotiationTiles {
  constructor(container, { answer }) {
    this.answer = answer;
    this.el = document.createElement("div");
    this.el.className = "panel negotiation-panel";
    this.el.id = "negotiation";
    this.el.hidden = true;
    this.el.innerHTML = `<div class="panel-title">Negotiation <span id="neg-phase" class="chip">—</span></div>
      <div class="neg-tiles">${TILES.map(([loa, label]) =>
        `<div class="neg-tile" data-loa="${loa}" data-state="disabled">${label}</div>`).join("")}</div>
      <div class="neg-bar" id="neg-bar" title="time left"><div class="neg-bar-fill" id="neg-bar-fill"></div></div>
      <div class="neg-line small"><span id="neg-text">—</span></div>
      <div class="neg-buttons">
        <button type="button" class="btn small" id="neg-accept" title="Accept (Enter)">Accept</button>
        <button type="button" class="btn small" id="neg-refuse" title="Refuse (Backspace, gamepad B)">Refuse</button>
      </div>`;
    container.after(this.el);
    this.el.querySelector("#neg-accept").addEventListener("click", (e) => { this.answer("accept"); e.target.blur(); });
    this.el.querySelector("#neg-refuse").addEventListener("click", (e) => { this.answer("refuse"); e.target.blur(); });
    this.state = null;
    window.addEventListener("keydown", (e) => {
      if (!this._answerable() || e.repeat) return;
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement) return;
      if (e.code === "Enter") { e.preventDefault(); this.answer("accept"); }
      if (e.code === "Backspace") { e.preventDefault(); this.answer("refuse"); }
    });
    this._padPrev = false;
    const poll = () => {
      const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
      const b = pads.length ? pads[0].buttons[1] : null;
      const down = !!b && (typeof b === "object" ? b.pressed : b > 0.5);
      if (down && !this._padPrev && this._answerable()) this.answer("refuse");
      this._padPrev = down;
      requestAnimationFrame(poll);
    };
    requestAnimationFrame(poll);
  }

  _answerable() {
    const n = this.state;
    return !!n && n.phase === "active" && !!n.ai_offer && !n.human_offer;
  }

  update(s) {
    const n = s.negotiation;
    this.state = n;
    // Shown only for a negotiating switcher (its status has a phase).
    this.el.hidden = !n || !n.phase;
    if (this.el.hidden) return;
    this.el.querySelector("#neg-phase").textContent = n.agreed ? "agreed" : n.phase;
    for (const tile of this.el.querySelectorAll(".neg-tile")) {
      const loa = tile.dataset.loa;
      let st = n.phase === "disabled" ? "disabled" : "enabled";
      if (n.phase === "active") {
        if (n.human_offer === loa) st = "human";
        else if (n.ai_offer === loa || (n.human_offer && n.human_offer !== loa)) st = "ai";
      }
      if (n.agreed) st = n.agreed === loa ? "agreed" : "disabled";
      tile.dataset.state = st;
    }
    const fill = this.el.querySelector("#neg-bar-fill");
    const active = n.phase === "active" && n.progress >= 0;
    fill.style.width = active ? `${Math.max(0, 100 * (1 - n.progress))}%` : "0%";
    let text = "no negotiation";
    if (n.agreed) text = `agreed: ${n.agreed}`;
    else if (active && n.human_offer) text = `your offer: ${n.human_offer} · ${n.remaining_s.toFixed(1)} s left`;
    else if (active && n.ai_offer) text = `robot offers ${n.ai_offer} · ${n.remaining_s.toFixed(1)} s left — Enter accepts, Backspace refuses`;
    else if (n.phase === "enabled") text = "press an LOA button to offer a change";
    this.el.querySelector("#neg-text").textContent = text;
    for (const id of ["#neg-accept", "#neg-refuse"]) this.el.querySelector(id).disabled = !this._answerable();
  }
}

/** Sends where the operator's attention is: focus (OCU / task panel / other), visibility, idle. */
export class OperatorStateSender {
  constructor({ send, taskPanel }) {
    this.send = send;
    this.taskPanel = taskPanel;
    this.lastInput = performance.now();
    this.last = "";
    this.lastSent = 0;
    const mark = () => { this.lastInput = performance.now(); };
    for (const ev of ["keydown", "pointerdown", "pointermove", "wheel"]) window.addEventListener(ev, mark, { passive: true });
    for (const ev of ["focusin", "focusout", "blur", "focus", "visibilitychange", "pointerdown"]) {
      window.addEventListener(ev, () => setTimeout(() => this.tick(true), 0));
    }
    document.addEventListener("visibilitychange", () => this.tick(true));
    setInterval(() => this.tick(false), 250);
  }

  sample() {
    const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
    if (pads.some((p) => p.buttons.some((b) => b.pressed) || p.axes.some((a) => Math.abs(a) > 0.15))) {
      this.lastInput = performance.now();
    }
    const active = document.activeElement;
    const inTask = this.taskPanel && !this.taskPanel.hidden && active && this.taskPanel.contains(active);
    const focus = !document.hasFocus() ? "other" : inTask ? "task" : "ocu";
    return { type: "operator_state", focus, visible: document.visibilityState === "visible",
      idle_s: Math.round((performance.now() - this.lastInput) / 100) / 10 };
  }

  tick(force) {
    const m = this.sample();
    const key = `${m.focus}|${m.visible}`;
    const now = performance.now();
    if (force || key !== this.last || now - this.lastSent >= SEND_EVERY_MS) {
      if (this.send(m)) { this.last = key; this.lastSent = now; }
    }
  }
}

/** The cognitive-availability chip in the status panel. */
export function renderOperatorState(el, s) {
  const o = s.operator_state;
  if (!el) return;
  el.hidden = !o;
  if (!o) return;
  el.dataset.available = String(o.available);
  el.textContent = `Operator ${o.available ? "available" : "unavailable"} · ${o.availability_deg.toFixed(1)}° · ${o.focus}`;
  el.title = "cognitive availability: 0° = attending the OCU (stand-in for a head-pose camera)";
}

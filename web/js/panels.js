// Status, "why" (EMICS transparency) and secondary-task panels. Pure DOM updates from state
// frames and events; nothing here sends commands except the task answer callback.

import { initiatorName } from "./alerts.js";

// The fuzzy switcher fires for speed >= -0.025 m/s iff E >= 0.073571... (EMICS.md).
export const SWITCH_BOUNDARY = 0.0736;
const EMA_SCALE = 0.1;  // the error is clamped to [0, 0.1] m/s
const WARMUP_TICKS = 16;

const $ = (id) => document.getElementById(id);

function fmt(x, digits = 2, unit = "") {
  return (typeof x === "number" && Number.isFinite(x)) ? `${x.toFixed(digits)}${unit}` : "—";
}

export class StatusPanel {
  constructor() {
    this.lastLoa = null;
  }

  update(s) {
    const ind = $("loa-indicator");
    if (s.loa !== this.lastLoa) {
      ind.dataset.loa = s.loa;
      $("loa-value").textContent = s.loa === "stop" ? "STOPPED" : s.loa;
      for (const b of document.querySelectorAll(".loa-btn")) {
        b.setAttribute("aria-pressed", String(b.dataset.loa === s.loa));
      }
      if (this.lastLoa !== null) {
        ind.classList.remove("flash");
        void ind.offsetWidth;  // restart the animation
        ind.classList.add("flash");
      }
      this.lastLoa = s.loa;
    }
    $("mode-value").textContent = s.mode;
    $("st-speed").textContent = fmt(s.velocity.v, 2, " m/s");
    $("st-turn").textContent = fmt(s.velocity.w, 2, " rad/s");
    $("st-coll").textContent = String(s.collisions);
    const g = $("st-goal");
    g.dataset.status = s.goal_status;
    g.textContent = s.goal_status;
    $("st-time").textContent = fmt(s.t, 1, " s");
    const flags = [];
    if (s.in_contact) flags.push(["in contact", "bad"]);
    if (s.noise_active) flags.push(["laser noise", "warn"]);
    if (s.comms) flags.push([`weak comms ${Math.round(s.comms.latency_ms || 0)} ms`, "warn"]);
    for (const r of s.active_regions || []) flags.push([`region ${r}`, ""]);
    if (s.completed) flags.push(["route completed", ""]);
    const key = JSON.stringify(flags);
    if (key !== this._flagsKey) {
      this._flagsKey = key;
      const box = $("st-flags");
      box.replaceChildren(...flags.map(([t, cls]) => {
        const el = document.createElement("span");
        el.className = `chip ${cls}`;
        el.textContent = t;
        return el;
      }));
    }
  }
}

export class WhyPanel {
  constructor() {
    $("ema-mark").style.left = `${(100 * SWITCH_BOUNDARY) / EMA_SCALE}%`;
    $("why-boundary").textContent = SWITCH_BOUNDARY.toFixed(4);
    this._rulesKey = "";
  }

  update(s) {
    const sw = s.switcher || {};
    const ema = typeof s.error_ema === "number" ? s.error_ema : sw.error_ema;
    const pct = Math.max(0, Math.min(1, (ema || 0) / EMA_SCALE)) * 100;
    $("ema-fill").style.width = `${pct}%`;
    $("ema-meter").classList.toggle("over", (ema || 0) >= SWITCH_BOUNDARY);
    $("ema-value").textContent = fmt(ema, 4, " m/s");
    $("why-raw").textContent = fmt(s.error, 3);
    $("why-speed").textContent = fmt(sw.speed ?? s.cmd.v, 2);
    $("why-output").textContent = sw.output == null ? "—" : fmt(sw.output, 3);
    $("why-state").textContent = switcherState(sw);
    $("why-reason").textContent = sw.reason || "";
    this._memberships(sw.memberships || {});
    this._rules(sw.rule_activations || []);
  }

  _memberships(m) {
    const box = $("why-members");
    const rows = [];
    for (const [input, terms] of Object.entries(m)) {
      for (const [term, mu] of Object.entries(terms || {})) rows.push([`${input} ${term}`, mu]);
    }
    if (box.childElementCount !== rows.length) {
      box.replaceChildren(...rows.map(() => {
        const el = document.createElement("div");
        el.className = "mf";
        el.innerHTML = "<span></span><span class=\"bar\"><i></i></span><span class=\"v\"></span>";
        return el;
      }));
    }
    rows.forEach(([label, mu], i) => {
      const el = box.children[i];
      el.children[0].textContent = label;
      el.children[1].firstChild.style.width = `${Math.max(0, Math.min(1, mu)) * 100}%`;
      el.children[2].textContent = fmt(mu, 2);
    });
  }

  _rules(acts) {
    const box = $("why-rules");
    const key = acts.map(([r]) => r).join("|");
    if (key !== this._rulesKey) {
      this._rulesKey = key;
      box.replaceChildren(...acts.map(([rule]) => {
        const li = document.createElement("li");
        const text = document.createElement("span");
        text.textContent = rule;
        const act = document.createElement("span");
        act.className = "act";
        li.append(act, text);
        return li;
      }));
    }
    acts.forEach(([, a], i) => {
      const li = box.children[i];
      li.classList.toggle("active", a > 0);
      li.firstChild.textContent = fmt(a, 2);
    });
  }

  /** An LOA change: for EMICS, explain it in words. */
  loaChanged(msg) {
    const box = $("last-switch");
    const r = msg.reasons || {};
    const at = fmt(msg.t, 1, " s");
    let text = `${at}: ${msg.previous || "?"} → ${msg.new} by ${initiatorName(msg.initiator)}`;
    if (msg.initiator === "emics") {
      text += ". " + explainEmics(r);
    } else if (r.reason) {
      text += ` (${r.reason})`;
    }
    box.textContent = text;
    box.hidden = false;
  }
}

/** The switcher's condition in one short phrase. */
export function switcherState(sw) {
  if (!sw || !sw.kind) return "no switcher";
  if (sw.gated) return "frozen: no active goal";
  if (sw.locked) {
    const left = (sw.lockout_ticks_left || 0) * 0.2;  // switcher ticks at 5 Hz
    return `locked out ${left.toFixed(1)} s`;
  }
  if (sw.warming_up) return `warming up (${WARMUP_TICKS} ticks)`;
  return sw.switch ? "switching" : "watching";
}

/** Words for an EMICS switch from the `loa_changed` reasons. */
export function explainEmics(r) {
  const ema = r.error_ema ?? (r.decision && r.decision.error_ema);
  const speed = r.speed ?? (r.decision && r.decision.speed);
  const parts = [];
  if (typeof ema === "number") {
    parts.push(`the goal-directed motion error (filtered) was ${ema.toFixed(4)} m/s, `
      + `${ema >= SWITCH_BOUNDARY ? "above" : "below"} the switching boundary ${SWITCH_BOUNDARY} m/s`);
  }
  if (typeof speed === "number") {
    parts.push(`commanded speed ${speed.toFixed(2)} m/s (${speed < -0.025 ? "reversing" : "not reversing"})`);
  }
  const acts = (r.decision && r.decision.rule_activations) || r.rule_activations || [];
  const fired = acts.filter(([, a]) => a > 0).map(([rule, a]) => `“${rule}” ${a.toFixed(2)}`);
  if (fired.length) parts.push(`rules: ${fired.join("; ")}`);
  let text = parts.length ? `Because ${parts.join("; ")}.` : "";
  if (r.reason) text += ` ${r.reason}.`;
  return text.trim();
}

export class TaskPanel {
  /** @param {(answer: object) => void} onAnswer */
  constructor(onAnswer) {
    this.onAnswer = onAnswer;
    this.current = null;
  }

  show(prompt) {
    this.current = prompt;
    $("task").hidden = false;
    $("task-kind").textContent = prompt.kind ? `· ${prompt.kind.replaceAll("_", " ")}` : "";
    $("task-question").textContent = prompt.question
      || (prompt.kind === "mental_rotation" ? "Are the two objects the same or different?"
        : "Answer the prompt");
    const choices = prompt.choices && prompt.choices.length ? prompt.choices : ["ok"];
    $("task-choices").replaceChildren(...choices.map((c) => {
      const b = document.createElement("button");
      b.type = "button";
      b.className = "btn";
      b.textContent = c;
      b.addEventListener("click", () => {
        this.onAnswer({ id: prompt.id, answer: c });
        this.hide();
        b.blur();
      });
      return b;
    }));
  }

  hide() {
    this.current = null;
    $("task").hidden = true;
  }
}

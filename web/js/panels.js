// Status, "why" (EMICS transparency) and secondary-task panels. Pure DOM updates from state
// frames and events; nothing here sends commands except the task answer callback.

import { initiatorName } from "./alerts.js";
import { drawFigure } from "./cubes.js";

// The fuzzy switcher fires for speed >= -0.025 m/s iff E >= 0.073571... (EMICS.md).
export const SWITCH_BOUNDARY = 0.0736;
const EMA_SCALE = 0.1;  // the error is clamped to [0, 0.1] m/s

const $ = (id) => document.getElementById(id);

function fmt(x, digits = 2, unit = "") {
  return (typeof x === "number" && Number.isFinite(x)) ? `${x.toFixed(digits)}${unit}` : "—";
}

export const MODE_TEXT = {
  teleop: "teleoperation only",
  autonomy: "autonomy only: set goals on the map",
  hi: "you switch the LOA",
  mi: "you and EMICS both switch",
  ri: "only EMICS switches",
};

export class StatusPanel {
  constructor() {
    this.lastLoa = null;
    this.route = [];
    this._routeKey = "";
  }

  /** The route (waypoint names in order) from the hello. */
  setRoute(route) {
    this.route = route || [];
    this._routeKey = "";
  }

  _routeLine(s) {
    const key = `${s.route_index}|${s.completed}|${this.route.join(",")}`;
    if (key === this._routeKey) return;
    this._routeKey = key;
    const box = $("st-route");
    if (!this.route.length) { box.textContent = ""; return; }
    const parts = [document.createTextNode("Route ")];
    this.route.forEach((name, i) => {
      if (i) parts.push(document.createTextNode(" → "));
      const el = document.createElement("span");
      el.textContent = name;
      if (s.completed || i < s.route_index) el.className = "done";
      else if (i === s.route_index) el.className = "next";
      parts.push(el);
    });
    parts.push(document.createTextNode(s.completed ? " · completed"
      : ` · next ${this.route[s.route_index] ?? "—"}`));
    box.replaceChildren(...parts);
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
    $("mode-desc").textContent = MODE_TEXT[s.mode] ? `· ${MODE_TEXT[s.mode]}` : "";
    this._routeLine(s);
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
    // The expert turning on the spot asks for 0 m/s, so a standing robot has no error and
    // EMICS does not take over (faithful to the original): say so rather than look stuck.
    const ex = s.expert_cmd;
    const rotating = ex && Math.abs(ex.v) < 0.005 && Math.abs(ex.w) > 0.01;
    $("why-reason").textContent = rotating
      ? `expert rotating in place: error 0${sw.reason ? ` (${sw.reason})` : ""}`
      : sw.reason || "";
    this._memberships(sw.memberships || {});
    this._rules(sw.rule_activations || []);
  }

  _memberships(m) {
    // One row per input: its name, then term / bar / degree for each fuzzy term.
    const box = $("why-members");
    const key = Object.entries(m).map(([k, t]) => `${k}:${Object.keys(t || {}).join(",")}`).join("|");
    if (key !== this._membersKey) {
      this._membersKey = key;
      box.replaceChildren(...Object.entries(m).map(([input, terms]) => {
        const row = document.createElement("div");
        row.className = "mrow";
        const head = document.createElement("span");
        head.className = "mhead";
        head.textContent = input;
        row.appendChild(head);
        for (const term of Object.keys(terms || {})) {
          const el = document.createElement("div");
          el.className = "mf";
          el.dataset.input = input;
          el.dataset.term = term;
          el.innerHTML = "<span></span><span class=\"bar\"><i></i></span><span class=\"v\"></span>";
          el.children[0].textContent = term;
          row.appendChild(el);
        }
        return row;
      }));
    }
    for (const el of box.querySelectorAll(".mf")) {
      const mu = (m[el.dataset.input] || {})[el.dataset.term];
      el.children[1].firstChild.style.width = `${Math.max(0, Math.min(1, mu || 0)) * 100}%`;
      el.children[2].textContent = fmt(mu, 2);
    }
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
  if (sw.warming_up) return "warming up";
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
    this.item = 0;
  }

  /**
   * Show a `task_prompt`. A prompt with `content.cards` (mental-rotation series) is answered
   * card by card ({id, item, response}); a prompt without content takes one choice
   * ({id, answer}); any other content gets a "Done" button ({id, end: true}) until a
   * task-specific panel replaces this generic one.
   */
  show(prompt) {
    this.current = prompt;
    this.item = 0;
    $("task").hidden = false;
    $("task-kind").textContent = prompt.kind ? `· ${prompt.kind.replaceAll("_", " ")}` : "";
    this._render();
  }

  _render() {
    const prompt = this.current;
    const cards = prompt.content && Array.isArray(prompt.content.cards) ? prompt.content.cards : null;
    const question = $("task-question");
    const figures = $("task-figures");
    if (cards) {
      const card = cards[this.item];
      question.textContent = `Card ${this.item + 1} of ${cards.length}: the same object, or its mirror image?`;
      figures.hidden = false;
      drawFigure($("task-fig-a"), card.a || {});
      drawFigure($("task-fig-b"), card.b || {});
    } else {
      figures.hidden = true;
      question.textContent = prompt.question
        || (prompt.kind === "mental_rotation" ? "Are the two objects the same or different?"
          : prompt.kind === "floor_plan" ? "Mark the victims, hazards and your path on the floor plan."
            : "Answer the prompt");
    }
    // Without a task-specific panel, a floor plan (done on paper) only needs "done".
    const generic = !cards && (prompt.content || prompt.kind === "floor_plan");
    const choices = generic ? ["done"]
      : (prompt.choices && prompt.choices.length ? prompt.choices : ["ok"]);
    $("task-choices").replaceChildren(...choices.map((c) => {
      const b = document.createElement("button");
      b.type = "button";
      b.className = "btn";
      b.textContent = c;
      b.addEventListener("click", () => {
        b.blur();
        if (cards) {
          this.onAnswer({ id: prompt.id, item: cards[this.item].index ?? this.item, response: c });
          this.item += 1;
          if (this.item >= cards.length) this.hide(); else this._render();
        } else if (generic) {
          this.onAnswer(prompt.content ? { id: prompt.id, end: true } : { id: prompt.id, answer: c });
          this.hide();
        } else {
          this.onAnswer({ id: prompt.id, answer: c });
          this.hide();
        }
      });
      return b;
    }));
  }

  hide() {
    this.current = null;
    $("task").hidden = true;
  }
}

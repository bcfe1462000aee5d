// Alerts on every LOA change, whoever caused it (EMICS.md): an alarm tone (Web Audio), about
// 1.2 s later synthetic speech naming the new LOA, and a visible notification naming the
// initiator. The server sends `loa_changed` followed by an `alert`; the alert drives sound and
// speech, the loa_changed the wording. Audio must be unlocked by a user gesture (the start click).

export const SPEECH = { teleoperation: "teleoperation", autonomy: "autonomy", stop: "stopped",
  shared: "shared control" };
// Tone per alert sound: the LOA alarm, and shared control's own rising chime.
const TONES = { alarm: [880, 660, 880, 660], chime: [523, 659, 784, 1047] };
export const SPEECH_DELAY_S = 1.2;
const INITIATOR = { operator: "the operator", emics: "EMICS", system: "the system" };
const TOAST_MS = 5000;

export function initiatorName(who) { return INITIATOR[who] || who || "unknown"; }

export class Alerts {
  /** @param {HTMLElement} toastBox */
  constructor(toastBox) {
    this.box = toastBox;
    this.ctx = null;
    this.pendingChange = null;
    this.fallbackTimer = null;
    this.log = [];  // what was announced (for tests and the experimenter)
  }

  /** Create/resume the AudioContext inside a user gesture. */
  unlock() {
    try {
      const AC = window.AudioContext || window.webkitAudioContext;
      if (AC && !this.ctx) this.ctx = new AC();
      if (this.ctx && this.ctx.state === "suspended") this.ctx.resume();
    } catch (err) {
      console.warn("audio unavailable:", err);
    }
  }

  /** A two-tone alarm (or another sound of TONES), ~0.7 s. */
  tone(sound = "alarm") {
    const ctx = this.ctx;
    if (!ctx) return false;
    const t0 = ctx.currentTime + 0.01;
    const gain = ctx.createGain();
    gain.gain.setValueAtTime(0.0001, t0);
    gain.connect(ctx.destination);
    const osc = ctx.createOscillator();
    osc.type = "square";
    osc.connect(gain);
    (TONES[sound] || TONES.alarm).forEach((f, i) => osc.frequency.setValueAtTime(f, t0 + i * 0.17));
    gain.gain.exponentialRampToValueAtTime(0.18, t0 + 0.02);
    gain.gain.setValueAtTime(0.18, t0 + 0.62);
    gain.gain.exponentialRampToValueAtTime(0.0001, t0 + 0.7);
    osc.start(t0);
    osc.stop(t0 + 0.72);
    return true;
  }

  speak(text) {
    if (!("speechSynthesis" in window) || !text) return false;
    try {
      const u = new SpeechSynthesisUtterance(text);
      u.rate = 1.0;
      u.lang = "en-GB";
      window.speechSynthesis.cancel();
      window.speechSynthesis.speak(u);
      return true;
    } catch (err) {
      console.warn("speech unavailable:", err);
      return false;
    }
  }

  /** Remember the change; the alert that follows announces it (or a fallback after 300 ms). */
  loaChanged(msg) {
    this.pendingChange = msg;
    clearTimeout(this.fallbackTimer);
    this.fallbackTimer = setTimeout(() => {
      if (this.pendingChange === msg) {
        this._announce(msg.new, msg.initiator, msg.new === "shared" ? "chime" : "alarm",
          SPEECH[msg.new] || msg.new, SPEECH_DELAY_S);
      }
    }, 300);
  }

  alert(msg) {
    if (msg.kind === "loa") {
      const change = this.pendingChange;
      this.pendingChange = null;
      clearTimeout(this.fallbackTimer);
      const loa = change ? change.new : (Object.keys(SPEECH).find((k) => SPEECH[k] === msg.speech) || msg.speech);
      this._announce(loa, msg.initiator || (change && change.initiator), msg.sound,
        msg.speech, msg.speech_delay_s ?? SPEECH_DELAY_S);
      return;
    }
    if (msg.sound) this.tone(msg.sound);
    if (msg.speech) setTimeout(() => this.speak(msg.speech), 1000 * (msg.speech_delay_s ?? 0));
    this.toast({ title: msg.text, kind: msg.kind === "deadman" ? "warning" : "info" });
  }

  _announce(loa, initiator, sound, speech, delayS) {
    if (sound) this.tone(sound);
    if (speech) setTimeout(() => this.speak(speech), 1000 * delayS);
    this.log.push({ loa, initiator, t: performance.now() });
    this.toast({
      title: `LOA → ${String(loa).toUpperCase()}`,
      body: `changed by ${initiatorName(initiator)}`,
      loa,
      kind: "loa",
    });
  }

  /** A notification card; `kind` info | loa | warning | error. */
  toast({ title, body = "", loa = "", kind = "info", ms = TOAST_MS }) {
    const el = document.createElement("div");
    el.className = "toast";
    el.dataset.kind = kind;
    if (loa) el.dataset.loa = loa;
    el.setAttribute("role", kind === "error" || kind === "loa" ? "alert" : "status");
    const t = document.createElement("div");
    t.className = "t-title";
    t.textContent = title;
    el.appendChild(t);
    if (body) {
      const b = document.createElement("div");
      b.className = "t-body";
      b.textContent = body;
      el.appendChild(b);
    }
    this.box.prepend(el);
    while (this.box.children.length > 4) this.box.lastChild.remove();
    setTimeout(() => {
      el.classList.add("leaving");
      setTimeout(() => el.remove(), 450);
    }, ms);
    return el;
  }
}

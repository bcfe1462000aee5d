// Alerts on every LOA change, whoever caused it (EMICS.md): an alarm tone (Web Audio), about
// 1.2 s later synthetic speech naming the new LOA, and a visible notification naming the
// initiator. The server sends `loa_changed` followed by an `alert`; the alert drives sound and
// speech, the loa_changed the wording. Audio must be unlocked by a user gesture (the start click).
// An LOA change is shown as a banner in the LOA's colour (never as an ordinary toast); it is
// announced once to screen readers (one live region, #sr-alert). Speech for an LOA that has been
// replaced before it was spoken is dropped (and speech in progress is cancelled). Toasts with the
// same text are coalesced into one with a repeat count.

export const SPEECH = { teleoperation: "teleoperation", autonomy: "autonomy", stop: "stopped",
  shared: "shared control" };
// Tone per alert sound: the LOA alarm, and shared control's own rising chime.
const TONES = { alarm: [880, 660, 880, 660], chime: [523, 659, 784, 1047] };
export const SPEECH_DELAY_S = 1.2;
const INITIATOR = { operator: "the operator", emics: "EMICS", system: "the system" };
const TOAST_MS = 5000;
const BANNER_MS = 4500;
const MAX_TOASTS = 3;

export function initiatorName(who) { return INITIATOR[who] || who || "unknown"; }

export class Alerts {
  /** @param {HTMLElement} toastBox */
  constructor(toastBox, { banner = null, announcer = null } = {}) {
    this.box = toastBox;
    this.banner = banner;        // the LOA-change banner element
    this.announcer = announcer;  // the one assertive live region
    this.ctx = null;
    this.pendingChange = null;
    this.fallbackTimer = null;
    this.speechTimer = null;
    this.bannerTimer = null;
    this.currentLoa = null;      // the latest LOA announced (speech for an older one is dropped)
    this.log = [];  // what was announced (for tests and the experimenter)
    this.toastLog = [];  // every toast asked for, coalesced or not (for tests)
  }

  /** Say ``text`` once to screen readers (assertive). */
  announce(text) {
    if (!this.announcer) return;
    // Re-setting the same text would not be announced again: clear first, set next frame.
    this.announcer.textContent = "";
    setTimeout(() => { this.announcer.textContent = text; }, 30);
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
    // A newer LOA replaces the older one's pending (or playing) speech.
    clearTimeout(this.speechTimer);
    if (this.currentLoa !== null && "speechSynthesis" in window) {
      try { window.speechSynthesis.cancel(); } catch { /* no speech */ }
    }
    this.currentLoa = loa;
    if (sound) this.tone(sound);
    if (speech) {
      this.speechTimer = setTimeout(() => {
        if (this.currentLoa === loa) this.speak(speech);
      }, 1000 * delayS);
    }
    this.log.push({ loa, initiator, t: performance.now() });
    const who = initiatorName(initiator);
    this.showBanner(loa, who);
    this.announce(`Level of autonomy: ${SPEECH[loa] || loa}, changed by ${who}`);
  }

  /** The LOA-change banner: the new LOA in its colour and who changed it. */
  showBanner(loa, who) {
    const b = this.banner;
    if (!b) return;
    b.dataset.loa = loa;
    b.querySelector(".b-loa").textContent = loa === "stop" ? "STOPPED" : String(loa).toUpperCase();
    b.querySelector(".b-who").textContent = `changed by ${who}`;
    b.hidden = false;
    b.classList.remove("show");
    void b.offsetWidth;  // restart the entry animation
    b.classList.add("show");
    clearTimeout(this.bannerTimer);
    this.bannerTimer = setTimeout(() => { b.hidden = true; }, BANNER_MS);
  }

  /** A notification card; `kind` info | warning | error. The same title and body again
   * coalesce into the visible card (a ×N count, its timer restarted). */
  toast({ title, body = "", loa = "", kind = "info", ms = TOAST_MS }) {
    const key = `${kind}|${title}|${body}`;
    this.toastLog.push(title);
    for (const old of this.box.children) {
      if (old.dataset.key === key && !old.classList.contains("leaving")) {
        const n = Number(old.dataset.count || 1) + 1;
        old.dataset.count = String(n);
        old.querySelector(".t-count").textContent = `×${n}`;
        clearTimeout(old._timer);
        old._timer = this._expire(old, ms);
        this.box.prepend(old);
        return old;
      }
    }
    const el = document.createElement("div");
    el.className = "toast";
    el.dataset.kind = kind;
    el.dataset.key = key;
    if (loa) el.dataset.loa = loa;
    const t = document.createElement("div");
    t.className = "t-title";
    t.textContent = title;
    const count = document.createElement("span");
    count.className = "t-count";
    t.appendChild(count);
    el.appendChild(t);
    if (body) {
      const b = document.createElement("div");
      b.className = "t-body";
      b.textContent = body;
      el.appendChild(b);
    }
    this.box.prepend(el);
    while (this.box.children.length > MAX_TOASTS) this.box.lastChild.remove();
    el._timer = this._expire(el, ms);
    return el;
  }

  _expire(el, ms) {
    return setTimeout(() => {
      el.classList.add("leaving");
      setTimeout(() => el.remove(), 450);
    }, ms);
  }
}

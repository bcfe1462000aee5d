// Teleoperation input: keyboard (W/A/S/D or arrows, a held-keys set) and gamepad (Gamepad API
// standard mapping). While the operator drives, a `teleop` command goes out at 20 Hz; when the
// input returns to rest exactly one zero command follows. Keys are forgotten on key-up, on window
// blur and when the page is hidden, so the robot can never be left driving by accident.
// A gamepad is read only when the browser maps it to the W3C "standard" layout
// (`pad.mapping === "standard"`): on any other mapping the button and axis indices mean
// something else (A could be STOP), so such a pad is ignored and reported as unsupported.

export const TELEOP_RATE_HZ = 20;
export const DEADZONE = 0.15;
// Gamepad standard mapping: Y (3) = teleoperation, A (0) = autonomy, LB (4) = stop.
export const PAD_BUTTONS = { 3: "teleoperation", 0: "autonomy", 4: "stop", 2: "shared" };

const KEYS = {
  ArrowUp: "fwd", KeyW: "fwd",
  ArrowDown: "back", KeyS: "back",
  ArrowLeft: "left", KeyA: "left",
  ArrowRight: "right", KeyD: "right",
};

/** Deadzone with rescaling: |x| < dz -> 0, then linear from 0 at dz to 1 at 1. */
export function applyDeadzone(x, dz = DEADZONE) {
  const a = Math.abs(x);
  if (a < dz) return 0;
  return Math.sign(x) * Math.min(1, (a - dz) / (1 - dz));
}

export class Teleop {
  /**
   * @param {{send: (v: number, w: number) => void, onLoa: (loa: string) => void,
   *          onSource?: (src: string) => void}} opts
   */
  constructor(opts) {
    this.send = opts.send;
    this.onLoa = opts.onLoa;
    this.onSource = opts.onSource || (() => {});
    this.onPads = opts.onPads || (() => {});  // ({supported: [ids], unsupported: [ids]})
    this._padsKey = "";
    this.limits = { max_v: 0.4, max_reverse_v: 0.4, max_w: 0.8 };
    this.held = new Set();
    this.padButtons = new Map();  // gamepad index -> previous pressed states
    this.driving = false;
    this.source = "—";
    this.enabled = true;
    this._bindKeys();
    this.timer = setInterval(() => this._tick(), 1000 / TELEOP_RATE_HZ);
  }

  setLimits(limits) { if (limits) this.limits = limits; }

  /** Forget all held keys (and therefore stop); the zero goes out at once. */
  releaseAll() {
    this.held.clear();
    if (!this._inTick) this._tick();
  }

  _bindKeys() {
    window.addEventListener("keydown", (e) => {
      if (isTyping(e.target)) return;
      const k = KEYS[e.code];
      if (k) {
        e.preventDefault();
        if (e.repeat) return;  // auto-repeat: the key is already in the held set
        this.held.add(k);
        this._tick();
        return;
      }
      if (e.repeat || e.ctrlKey || e.metaKey || e.altKey) return;
      if (e.code === "Space") { e.preventDefault(); this.onLoa("stop"); }
      else if (e.code === "Digit1") this.onLoa("teleoperation");
      else if (e.code === "Digit2") this.onLoa("autonomy");
      else if (e.code === "Digit4") this.onLoa("shared");
    });
    window.addEventListener("keyup", (e) => {
      const k = KEYS[e.code];
      if (k) {
        this.held.delete(k);
        this._tick();
      }
    });
    window.addEventListener("blur", () => this.releaseAll());
    document.addEventListener("visibilitychange", () => {
      if (document.visibilityState !== "visible") this.releaseAll();
    });
  }

  _keyboardCommand() {
    const h = this.held;
    const fwd = (h.has("fwd") ? 1 : 0) - (h.has("back") ? 1 : 0);
    const turn = (h.has("left") ? 1 : 0) - (h.has("right") ? 1 : 0);
    if (!fwd && !turn) return null;
    const v = fwd > 0 ? fwd * this.limits.max_v : fwd * this.limits.max_reverse_v;
    return { v, w: turn * this.limits.max_w };
  }

  _gamepadCommand() {
    const pads = typeof navigator.getGamepads === "function" ? navigator.getGamepads() : [];
    let cmd = null;
    const requests = [];
    const supported = [];
    const unsupported = [];
    for (const pad of pads || []) {
      if (!pad || !pad.connected) continue;
      if (pad.mapping !== "standard") {
        unsupported.push(pad.id || `gamepad ${pad.index}`);
        this.padButtons.delete(pad.index);
        continue;
      }
      supported.push(pad.id || `gamepad ${pad.index}`);
      // LOA buttons on the press edge.
      const prev = this.padButtons.get(pad.index) || [];
      const now = pad.buttons.map((b) => (typeof b === "object" ? b.pressed : b > 0.5));
      this.padButtons.set(pad.index, now);
      for (const [idx, loa] of Object.entries(PAD_BUTTONS)) {
        if (now[idx] && !prev[idx]) requests.push(loa);
      }
      if (cmd) continue;
      const ax = pad.axes || [];
      const fwd = applyDeadzone(-(ax[1] || 0));
      const turn = applyDeadzone(-(ax[0] || 0));  // stick left (negative x) turns CCW
      if (fwd || turn) {
        const v = fwd > 0 ? fwd * this.limits.max_v : fwd * this.limits.max_reverse_v;
        cmd = { v, w: turn * this.limits.max_w };
      }
    }
    const key = `${supported.join("|")}#${unsupported.join("|")}`;
    if (key !== this._padsKey) {
      this._padsKey = key;
      this.onPads({ supported, unsupported });
    }
    for (const loa of requests) this.onLoa(loa);
    return cmd;
  }

  _tick() {
    this._inTick = true;
    try {
      this._step();
    } finally {
      this._inTick = false;
    }
  }

  _step() {
    const pad = this._gamepadCommand();
    const kb = this._keyboardCommand();
    const cmd = pad || kb;
    const source = pad ? "gamepad" : kb ? "keyboard" : "—";
    if (source !== this.source) { this.source = source; this.onSource(source); }
    if (!this.enabled) return;
    if (cmd) {
      this.driving = true;
      this.send(round3(cmd.v), round3(cmd.w));
    } else if (this.driving) {
      this.driving = false;
      this.send(0, 0);  // exactly one zero on release
    }
  }
}

function round3(x) { return Math.round(x * 1000) / 1000 + 0; }

function isTyping(el) {
  return el && (el.tagName === "INPUT" || el.tagName === "TEXTAREA" || el.tagName === "SELECT"
    || el.isContentEditable);
}

// WebSocket connection to one session (protocol v1, docs/protocol.md): sends commands with a
// sequence number, measures the round trip with ping/pong and reconnects with back-off.

const PING_INTERVAL_MS = 2000;
const RECONNECT_MIN_MS = 500;
const RECONNECT_MAX_MS = 5000;
// Close codes after which reconnecting cannot help.
const FINAL_CODES = new Map([
  [4403, "refused: cross-site page"],
  [4404, "no such session"],
  [4409, "session full"],
  [4410, "session closed"],
  [1011, "session failed on the server"],
]);

export class Connection {
  /**
   * @param {string} sessionId
   * @param {{observer?: boolean, onMessage: (m: object) => void,
   *          onStatus: (state: string, detail: string) => void,
   *          onLatency?: (ms: number) => void}} opts
   */
  constructor(sessionId, opts) {
    this.sessionId = sessionId;
    this.observer = !!opts.observer;
    this.onMessage = opts.onMessage;
    this.onStatus = opts.onStatus;
    this.onLatency = opts.onLatency || (() => {});
    this.ws = null;
    this.seq = 0;
    this.state = "idle";
    this.backoff = RECONNECT_MIN_MS;
    this.stopped = false;
    this.pingTimer = null;
    this.reconnectTimer = null;
    this.rttMs = null;
  }

  url() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const q = this.observer ? "?role=observer" : "";
    return `${scheme}://${location.host}/ws/sessions/${encodeURIComponent(this.sessionId)}${q}`;
  }

  connect() {
    if (this.stopped) return;
    this._setState(this.state === "idle" ? "connecting" : "reconnecting", "");
    let ws;
    try {
      ws = new WebSocket(this.url());
    } catch (err) {
      this._scheduleReconnect(String(err));
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      this.backoff = RECONNECT_MIN_MS;
      this._setState("open", "");
      if (this.pendingTakeOver) {  // clicked while (re)connecting: the person still means it
        this.pendingTakeOver = false;
        this._raw({ type: "take_over" });
      }
      this._ping();
      clearInterval(this.pingTimer);
      this.pingTimer = setInterval(() => this._ping(), PING_INTERVAL_MS);
    };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch { return; }
      if (msg.type === "pong") {
        this.rttMs = Math.max(0, performance.now() - msg.client_time * 1000);
        this.onLatency(this.rttMs);
      }
      this.onMessage(msg);
    };
    ws.onclose = (ev) => {
      clearInterval(this.pingTimer);
      if (this.ws !== ws) return;
      this.ws = null;
      const final = FINAL_CODES.get(ev.code);
      if (final || this.stopped) {
        this.stopped = true;
        this._setState("closed", final || "closed");
        return;
      }
      this._scheduleReconnect(`connection lost (${ev.code})`);
    };
    ws.onerror = () => { /* onclose follows and handles it */ };
  }

  _scheduleReconnect(detail) {
    this._setState("reconnecting", detail);
    clearTimeout(this.reconnectTimer);
    this.reconnectTimer = setTimeout(() => this.connect(), this.backoff);
    this.backoff = Math.min(RECONNECT_MAX_MS, this.backoff * 2);
  }

  _setState(state, detail) {
    this.state = state;
    this.onStatus(state, detail);
  }

  _ping() {
    // client_time is the page's monotonic clock in seconds: the round trip is now - it.
    this._raw({ type: "ping", client_time: performance.now() / 1000 });
  }

  _raw(obj) {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify(obj));
      return true;
    }
    return false;
  }

  /** Send a command with the next sequence number; returns the seq or null when offline. */
  send(obj) {
    const seq = ++this.seq;
    return this._raw({ ...obj, seq }) ? seq : null;
  }

  /** take_over carries no seq. Clicked while (re)connecting, it is sent once the socket is
   * open (never dropped); returns whether it was sent now. */
  takeOver() {
    if (this._raw({ type: "take_over" })) return true;
    this.pendingTakeOver = !this.stopped;
    return false;
  }

  close() {
    this.stopped = true;
    clearInterval(this.pingTimer);
    clearTimeout(this.reconnectTimer);
    if (this.ws) this.ws.close(1000, "bye");
  }
}

// The robot camera: a viser scene served by the OCU server on its own port, embedded as an
// iframe. The server drives the viewpoint; the page only embeds it. Keyboard focus must never
// stay inside the iframe (the operator's keys drive the robot), so any focus the iframe takes is
// handed straight back to the OCU page — unless this page must never take the focus (an
// observer page, or an OCU embedded in the experimenter's console): then nothing is grabbed.
// "LIVE" is shown only while pictures can arrive: the iframe loaded, the OCU link is up and
// the camera server reports this view connected (polled with ?start=false). After a reconnect
// (e.g. a server restart) the page re-reads the camera URL.

// The viser page is laid out at this size (its desktop layout) and scaled to fit the box.
export const CAMERA_W = 960;
export const CAMERA_H = 540;
const POLL_MS = 2000;

export class CameraView {
  /**
   * @param {HTMLIFrameElement} iframe
   * @param {HTMLElement} placeholder
   * @param {HTMLElement} stateLabel
   * @param {HTMLElement} focusTarget element to give the focus back to
   */
  constructor(iframe, placeholder, stateLabel, focusTarget, { grabFocus = true } = {}) {
    this.iframe = iframe;
    this.placeholder = placeholder;
    this.label = stateLabel;
    this.focusTarget = focusTarget;
    // grabFocus: a boolean or a function asked each time (e.g. "only while driving").
    this.grabFocus = typeof grabFocus === "function" ? grabFocus : () => grabFocus;
    this.url = null;
    this.sessionId = null;
    this.loaded = false;
    this.viewers = null;      // viewers the camera server reports (null: unknown)
    this.linkUp = false;      // the OCU's own connection delivers state frames
    this.pollTimer = null;
    this.retry = false;
    new ResizeObserver(() => this._fit()).observe(iframe.parentElement);
    const reclaim = () => this.reclaimFocus();
    if (grabFocus) {  // (a function: the listeners are installed, the check is in reclaim)
      // A click in the iframe blurs our window: take the focus back right after.
      window.addEventListener("blur", () => setTimeout(reclaim, 0));
      iframe.addEventListener("pointerleave", reclaim);
      iframe.addEventListener("mouseleave", reclaim);
    }
    iframe.addEventListener("load", () => {
      this.loaded = Boolean(this.url);
      this._label();
      reclaim();
    });
  }

  /** The OCU link state (true while state frames arrive). */
  setLink(up) {
    if (up === this.linkUp) return;
    this.linkUp = up;
    this._label();
  }

  /** Whether pictures can be arriving now. */
  get live() {
    return this.loaded && this.linkUp && this.viewers !== null && this.viewers > 0
      && !this.iframe.hidden;
  }

  _label() {
    if (this.iframe.hidden) return;
    const live = this.live;
    this.label.textContent = live ? "live" : this.loaded ? "no picture" : "connecting…";
    this.label.dataset.live = String(live);
  }

  async _poll() {
    if (!this.sessionId) return;
    if (this.iframe.hidden) {
      if (this.retry) this.start(this.sessionId);  // all views were in use: try again
      return;
    }
    try {
      const r = await fetch(`/api/sessions/${encodeURIComponent(this.sessionId)}/camera?start=false`);
      const info = r.ok ? await r.json() : null;
      if (info && !info.enabled && this.url) {
        // Our view was released or the server restarted: ask for a (new) one.
        this.viewers = 0;
        this._label();
        this.start(this.sessionId);
        return;
      }
      this.viewers = info ? info.clients : null;
    } catch {
      this.viewers = null;
    }
    this._label();
  }

  _fit() {
    const box = this.iframe.parentElement.getBoundingClientRect();
    const k = Math.min(box.width / CAMERA_W, box.height / CAMERA_H) || 1;
    this.iframe.style.transform = `scale(${k})`;
  }

  reclaimFocus() {
    if (!this.grabFocus()) return;
    if (document.activeElement === this.iframe || !document.hasFocus()) {
      this.iframe.blur();
      window.focus();
      this.focusTarget.focus({ preventScroll: true });
    }
  }

  async start(sessionId) {
    this.sessionId = sessionId;
    clearInterval(this.pollTimer);
    this.pollTimer = setInterval(() => this._poll(), POLL_MS);
    this.label.textContent = "starting…";
    this.label.dataset.live = "false";
    this.placeholder.textContent = "camera starting…";
    this.placeholder.hidden = false;
    let info;
    try {
      const r = await fetch(`/api/sessions/${encodeURIComponent(sessionId)}/camera`);
      if (!r.ok) {
        this._off(r.status === 404 ? "camera not available on this server" : `camera error ${r.status}`);
        return;
      }
      info = await r.json();
    } catch (err) {
      this._off(`camera unavailable (${err})`);
      return;
    }
    if (!info.enabled || !info.url) {
      this._off(info.reason || "camera disabled");
      return;
    }
    const url = isolatedUrl(info.url);
    this.viewers = info.clients ?? null;
    if (this.url !== url) {
      this.url = url;
      this.loaded = false;
      this.iframe.src = url;
    }
    this.iframe.hidden = false;
    this.placeholder.hidden = true;
    this._label();
  }

  _off(reason) {
    this.retry = /in use/.test(reason);
    this.url = null;
    this.loaded = false;
    this.iframe.removeAttribute("src");
    this.iframe.hidden = true;
    this.placeholder.hidden = false;
    this.placeholder.textContent = reason;
    this.label.textContent = "off";
  }
}

/**
 * The camera URL on a *different site* than this page when both are on loopback (127.0.0.1 vs
 * localhost), so that the browser renders the 3D view in its own process: a slow (software)
 * WebGL renderer then cannot stall the OCU page's keyboard and map handling.
 */
export function isolatedUrl(url) {
  try {
    const u = new URL(url);
    if (u.hostname === location.hostname) {
      if (u.hostname === "127.0.0.1") u.hostname = "localhost";
      else if (u.hostname === "localhost") u.hostname = "127.0.0.1";
    }
    return u.toString();
  } catch {
    return url;
  }
}

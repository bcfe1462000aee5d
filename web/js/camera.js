// The robot camera: a viser scene served by the OCU server on its own port, embedded as an
// iframe. The server drives the viewpoint; the page only embeds it. Keyboard focus must never
// stay inside the iframe (the operator's keys drive the robot), so any focus the iframe takes is
// handed straight back to the OCU page.

// The viser page is laid out at this size (its desktop layout) and scaled to fit the box.
export const CAMERA_W = 960;
export const CAMERA_H = 540;

export class CameraView {
  /**
   * @param {HTMLIFrameElement} iframe
   * @param {HTMLElement} placeholder
   * @param {HTMLElement} stateLabel
   * @param {HTMLElement} focusTarget element to give the focus back to
   */
  constructor(iframe, placeholder, stateLabel, focusTarget) {
    this.iframe = iframe;
    this.placeholder = placeholder;
    this.label = stateLabel;
    this.focusTarget = focusTarget;
    this.url = null;
    new ResizeObserver(() => this._fit()).observe(iframe.parentElement);
    const reclaim = () => this.reclaimFocus();
    // A click in the iframe blurs our window: take the focus back right after.
    window.addEventListener("blur", () => setTimeout(reclaim, 0));
    iframe.addEventListener("pointerleave", reclaim);
    iframe.addEventListener("mouseleave", reclaim);
    iframe.addEventListener("load", () => {
      this.label.textContent = "live";
      reclaim();
    });
  }

  _fit() {
    const box = this.iframe.parentElement.getBoundingClientRect();
    const k = Math.min(box.width / CAMERA_W, box.height / CAMERA_H) || 1;
    this.iframe.style.transform = `scale(${k})`;
  }

  reclaimFocus() {
    if (document.activeElement === this.iframe || !document.hasFocus()) {
      this.iframe.blur();
      window.focus();
      this.focusTarget.focus({ preventScroll: true });
    }
  }

  async start(sessionId) {
    this.label.textContent = "starting…";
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
    if (this.url !== url) {
      this.url = url;
      this.iframe.src = url;
    }
    this.iframe.hidden = false;
    this.placeholder.hidden = true;
  }

  _off(reason) {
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

// The map view: static map (drawn once into an offscreen canvas, then composited), laser points,
// global path, goal arrow, robot footprint with heading and a short trail. Pan (right/middle drag
// or Shift+drag), zoom (wheel, around the cursor), follow the robot. Left press + drag sets a
// navigation goal: the press is the position, the drag direction the heading (RViz "2D Nav Goal");
// with the pose tool (P) the same drag is a "2D Pose Estimate". Keyboard goal: Enter on the
// focused map shows a cursor (arrows move it, R/F rotate, Enter sets, Escape cancels).
// Layers (RViz displays): local costmap (RViz "costmap" colours), global plan, laser, 1 m grid,
// particle cloud. World frame: x right, y up (m); the screen y axis points down.

export const COLORS = {
  outside: "#3b4048",
  laser: "rgb(255, 32, 32)",
  path: "rgb(34, 197, 94)",
  goal: "rgb(47, 107, 255)",
  robotFill: "rgba(242, 169, 59, 0.55)",
  robotLine: "rgb(242, 169, 59)",
  estimate: "rgb(0, 120, 150)",  // dark cyan: visible on white free space and grey unknown
  pose: "rgba(22, 163, 74, 0.9)",  // the pose-estimate drag arrow (green, as RViz)
  particle: "rgb(220, 38, 127)",
  grid: "rgba(120, 130, 145, 0.55)",
  cursor: "rgb(217, 70, 239)",
  trail: "rgba(242, 169, 59, 0.5)",
  waypoint: "rgb(168, 85, 247)",
  drag: "rgba(47, 107, 255, 0.85)",
};

// Pioneer 3-DX footprint corners in the robot frame (m), EMICS.md.
const FOOTPRINT = [[0.22, 0.21], [0.22, -0.21], [-0.23, -0.21], [-0.23, 0.21]];
const TRAIL_MAX = 240;       // points kept (~ the last 12 m at 5 cm spacing)
const TRAIL_STEP_M = 0.05;   // minimum spacing between trail points
const DRAG_MIN_PX = 8;       // a drag shorter than this sets no heading
const CURSOR_STEP_M = 0.1;   // keyboard cursor step (Shift: 5x)
const CURSOR_TURN = Math.PI / 12;  // R/F heading step (15 deg)
export const DEFAULT_LAYERS = { costmap: false, plan: true, laser: true, grid: false,
  particles: false };

/** RViz's "costmap" colour scheme for a costmap_2d cost (0..255): [r, g, b, a]. The cost is
 * first translated to an occupancy value as costmap_2d's publisher does (253 -> 99 inscribed,
 * 254 -> 100 lethal, 255 -> -1 unknown, 1..252 -> 1..98), then coloured as RViz's palette:
 * free transparent, 1..98 blue -> red, 99 cyan, 100 purple, unknown transparent here. */
export function costmapColour(cost) {
  if (cost === 0 || cost === 255) return [0, 0, 0, 0];
  if (cost === 254) return [255, 0, 255, 255];
  if (cost === 253) return [0, 255, 255, 255];
  const occ = 1 + Math.floor((97 * (cost - 1)) / 251);
  const v = Math.floor((255 * occ) / 100);
  return [v, 0, 255 - v, 255];
}
export class MapView {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{onGoal: (x: number, y: number, theta: number) => void,
   *          onFollowChange?: (on: boolean) => void}} opts
   */
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onGoal = opts.onGoal;
    this.onPoseEstimate = opts.onPoseEstimate || (() => {});
    this.onToolChange = opts.onToolChange || (() => {});
    this.layers = { ...DEFAULT_LAYERS };
    this.costmap = null;      // {img: canvas, x0, y0, w, h} of the latest costmap layer
    this.particles = [];
    this.tool = "goal";       // 'goal' | 'pose' (one pose estimate, then back to goals)
    this.cursor = null;       // keyboard goal cursor {x, y, theta} (world)
    this.onFollowChange = opts.onFollowChange || (() => {});
    this.map = null;          // {img: offscreen canvas, x0, y0, w, h (m)}
    this.waypoints = {};
    this.state = null;        // latest state frame
    this.scan = null;         // latest scan (+ precomputed world points)
    this.path = [];
    this.trail = [];
    this.view = { cx: 0, cy: 0, scale: 40 };  // world centre (m), px per m
    this.follow = false;
    this.drag = null;         // {mode: 'goal'|'pan', ...}
    this.dirty = true;
    this.cssW = 1;
    this.cssH = 1;
    this.dpr = 1;
    this._fitted = false;
    this.userView = false;    // the operator panned/zoomed: keep the view on resize
    this.overlays = [];       // extra layers: fn(ctx, view) drawn after the waypoints (intent.js)
    this._win = [window.innerWidth, window.innerHeight];
    this._bindInput();
    this._bindKeys();
    new ResizeObserver(() => this._resize()).observe(canvas);
    this._resize();
    const loop = () => {
      if (this.dirty) this._draw();
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  // ------------------------------------------------------------------ data
  /** Decode the hello's map PNG once into an offscreen canvas. */
  async setMap(mapMsg, waypoints) {
    const img = new Image();
    img.src = `data:image/png;base64,${mapMsg.png_base64}`;
    await img.decode();
    const off = document.createElement("canvas");
    off.width = img.naturalWidth;
    off.height = img.naturalHeight;
    off.getContext("2d").drawImage(img, 0, 0);
    this.map = {
      img: off,
      x0: mapMsg.origin.x,
      y0: mapMsg.origin.y,
      w: mapMsg.width * mapMsg.resolution,
      h: mapMsg.height * mapMsg.resolution,
    };
    this.waypoints = waypoints || {};
    if (!this._fitted) this.fit();
    this.dirty = true;
  }

  setState(s) {
    this.state = s;
    if (s.scan) this._setScan(s.scan);
    if (s.path) this.path = s.path.points || [];
    const p = s.pose;
    const last = this.trail[this.trail.length - 1];
    if (!last || Math.hypot(p.x - last[0], p.y - last[1]) >= TRAIL_STEP_M) {
      this.trail.push([p.x, p.y]);
      if (this.trail.length > TRAIL_MAX) this.trail.shift();
    }
    if (this.follow) { this.view.cx = p.x; this.view.cy = p.y; }
    this.dirty = true;
  }

  _setScan(scan) {
    // World points of the returns: beam i at angle_min + i * increment in the laser frame.
    const { x, y, theta } = scan.pose;
    const maxCm = scan.range_max * 100;
    const pts = new Float32Array(scan.ranges.length * 2);
    let n = 0;
    for (let i = 0; i < scan.ranges.length; i++) {
      const rcm = scan.ranges[i];
      if (rcm >= maxCm || rcm <= 0) continue;
      const a = theta + scan.angle_min + i * scan.angle_increment;
      const r = rcm / 100;
      pts[n++] = x + r * Math.cos(a);
      pts[n++] = y + r * Math.sin(a);
    }
    this.scan = { pts, n: n / 2 };
  }

  clearTrail() { this.trail = []; this.dirty = true; }

  setLayers(layers) { this.layers = { ...DEFAULT_LAYERS, ...layers }; this.dirty = true; }

  /** A `layers` message: decode the costmap into an RViz-coloured image; keep the cloud. */
  setLayerData(msg) {
    if ("particles" in msg) this.particles = msg.particles || [];
    if ("costmap" in msg) {
      const c = msg.costmap;
      if (!c) {
        this.costmap = null;
      } else {
        const raw = atob(c.data_base64);
        const img = document.createElement("canvas");
        img.width = c.width;
        img.height = c.height;
        const g = img.getContext("2d");
        const data = g.createImageData(c.width, c.height);
        for (let row = 0; row < c.height; row++) {
          for (let col = 0; col < c.width; col++) {
            // Row 0 of the costmap is the lowest y: flip into image rows (row 0 = top).
            const [r, gg, b, a] = costmapColour(raw.charCodeAt(row * c.width + col));
            const k = ((c.height - 1 - row) * c.width + col) * 4;
            data.data[k] = r; data.data[k + 1] = gg; data.data[k + 2] = b; data.data[k + 3] = a;
          }
        }
        g.putImageData(data, 0, 0);
        this.costmap = { img, x0: c.origin_x, y0: c.origin_y, w: c.width * c.resolution,
          h: c.height * c.resolution };
      }
    }
    this.dirty = true;
  }

  setTool(tool) {
    this.tool = tool === "pose" ? "pose" : "goal";
    this.onToolChange(this.tool);
    this.dirty = true;
  }
  setFollow(on) {
    this.follow = !!on;
    if (this.follow && this.state) {
      this.view.cx = this.state.pose.x;
      this.view.cy = this.state.pose.y;
    }
    this.onFollowChange(this.follow);
    this.dirty = true;
  }

  fit() {
    if (!this.map) return;
    const m = this.map;
    const pad = 16;
    this.view.scale = Math.max(1, Math.min((this.cssW - 2 * pad) / m.w, (this.cssH - 2 * pad) / m.h));
    this.view.cx = m.x0 + m.w / 2;
    this.view.cy = m.y0 + m.h / 2;
    this._fitted = true;
    this.userView = false;
    this.dirty = true;
  }

  zoom(factor, sx = this.cssW / 2, sy = this.cssH / 2) {
    const before = this.toWorld(sx, sy);
    this.userView = true;
    this.view.scale = Math.min(800, Math.max(2, this.view.scale * factor));
    if (this.follow) { this.dirty = true; return; }
    const after = this.toWorld(sx, sy);
    this.view.cx += before[0] - after[0];
    this.view.cy += before[1] - after[1];
    this.dirty = true;
  }

  // ------------------------------------------------------------------ transforms
  toScreen(x, y) {
    const v = this.view;
    return [(x - v.cx) * v.scale + this.cssW / 2, this.cssH / 2 - (y - v.cy) * v.scale];
  }

  toWorld(sx, sy) {
    const v = this.view;
    return [(sx - this.cssW / 2) / v.scale + v.cx, (this.cssH / 2 - sy) / v.scale + v.cy];
  }

  _resize() {
    const r = this.canvas.getBoundingClientRect();
    const oldW = this.cssW;
    const oldH = this.cssH;
    this.dpr = window.devicePixelRatio || 1;
    this.cssW = Math.max(1, r.width);
    this.cssH = Math.max(1, r.height);
    this.canvas.width = Math.round(this.cssW * this.dpr);
    this.canvas.height = Math.round(this.cssH * this.dpr);
    // Re-fit only when the window itself changed size; a panel opening inside the page (the
    // task panel) keeps the map still: the world point under the top-left corner stays put.
    const win = [window.innerWidth, window.innerHeight];
    const windowChanged = win[0] !== this._win[0] || win[1] !== this._win[1];
    this._win = win;
    if (this.map && (!this._fitted || (windowChanged && !this.userView && !this.follow))) {
      this.fit();
    } else if (!this.follow && this._fitted) {
      this.view.cx += (this.cssW - oldW) / (2 * this.view.scale);
      this.view.cy -= (this.cssH - oldH) / (2 * this.view.scale);
    }
    this.dirty = true;
  }

  // ------------------------------------------------------------------ keyboard goal cursor
  /** Keys on the focused map; the cursor's keys never reach teleop while it is shown. */
  _bindKeys() {
    this.canvas.addEventListener("keydown", (e) => {
      if (e.ctrlKey || e.metaKey || e.altKey) return;
      if (e.code === "Enter" || e.code === "NumpadEnter") {
        e.preventDefault();
        e.stopPropagation();
        if (e.repeat) return;
        if (this.cursor) {
          const c = this.cursor;
          this.cursor = null;
          if (this.tool === "pose") { this.setTool("goal"); this.onPoseEstimate(c.x, c.y, c.theta); }
          else this.onGoal(c.x, c.y, c.theta);
        } else {
          this.startCursor();
        }
        this.dirty = true;
        return;
      }
      if (!this.cursor) return;
      const step = CURSOR_STEP_M * (e.shiftKey ? 5 : 1);
      const moves = { ArrowUp: [0, step], ArrowDown: [0, -step], ArrowLeft: [-step, 0],
        ArrowRight: [step, 0] };
      if (moves[e.code]) {
        this.cursor.x += moves[e.code][0];
        this.cursor.y += moves[e.code][1];
      } else if (e.code === "KeyR") {
        this.cursor.theta = wrap(this.cursor.theta + CURSOR_TURN);
      } else if (e.code === "KeyF") {
        this.cursor.theta = wrap(this.cursor.theta - CURSOR_TURN);
      } else if (e.code === "Escape") {
        this.cursor = null;
      } else if (e.code === "Space") {
        this.cursor = null;  // Space still stops: drop the cursor and let teleop see the key
        this.dirty = true;
        return;
      } else if (!["KeyW", "KeyA", "KeyS", "KeyD"].includes(e.code)) {
        return;  // other keys (LOA digits, ...) keep working
      }
      // (W/A/S/D fall through: swallowed, no driving while the cursor is shown)
      e.preventDefault();
      e.stopPropagation();
      this.dirty = true;
    });
    this.canvas.addEventListener("blur", () => { if (this.cursor) { this.cursor = null; this.dirty = true; } });
  }

  /** Show the keyboard cursor at the robot (or the map centre), facing the robot's heading. */
  startCursor() {
    const p = this.state ? this.state.pose : null;
    const m = this.map;
    this.cursor = p ? { x: p.x, y: p.y, theta: p.theta }
      : { x: m ? m.x0 + m.w / 2 : 0, y: m ? m.y0 + m.h / 2 : 0, theta: 0 };
    this.dirty = true;
  }

  // ------------------------------------------------------------------ input
  _bindInput() {
    const c = this.canvas;
    c.addEventListener("contextmenu", (e) => e.preventDefault());
    c.addEventListener("pointerdown", (e) => {
      const [sx, sy] = this._local(e);
      c.setPointerCapture(e.pointerId);
      this.cursor = null;
      if (e.button === 0 && !e.shiftKey) {
        const [wx, wy] = this.toWorld(sx, sy);
        this.drag = { mode: "goal", sx, sy, wx, wy, ex: sx, ey: sy };
      } else {
        this.drag = { mode: "pan", sx, sy, cx: this.view.cx, cy: this.view.cy };
        this.userView = true;
        c.classList.add("panning");
        if (this.follow) this.setFollow(false);
      }
      e.preventDefault();
      this.dirty = true;
    });
    c.addEventListener("pointermove", (e) => {
      if (!this.drag) return;
      const [sx, sy] = this._local(e);
      if (this.drag.mode === "goal") {
        this.drag.ex = sx;
        this.drag.ey = sy;
      } else {
        this.view.cx = this.drag.cx - (sx - this.drag.sx) / this.view.scale;
        this.view.cy = this.drag.cy + (sy - this.drag.sy) / this.view.scale;
      }
      this.dirty = true;
    });
    const finish = (e, cancelled) => {
      const d = this.drag;
      if (!d) return;
      this.drag = null;
      c.classList.remove("panning");
      this.dirty = true;
      if (d.mode !== "goal" || cancelled) return;
      const [sx, sy] = this._local(e);
      const dx = sx - d.sx;
      const dy = sy - d.sy;
      const pose = this.tool === "pose";
      let theta;
      if (Math.hypot(dx, dy) >= DRAG_MIN_PX) {
        theta = Math.atan2(-dy, dx);  // screen y is down, world y is up
      } else if (pose) {
        theta = this.state ? this.state.pose_estimate.theta : 0;  // keep the believed heading
      } else if (this.state) {
        // A plain click: face along the way from the robot to the goal.
        theta = Math.atan2(d.wy - this.state.pose.y, d.wx - this.state.pose.x);
      } else {
        theta = 0;
      }
      if (pose) {
        this.setTool("goal");
        this.onPoseEstimate(d.wx, d.wy, theta);
      } else {
        this.onGoal(d.wx, d.wy, theta);
      }
    };
    c.addEventListener("pointerup", (e) => finish(e, false));
    c.addEventListener("pointercancel", (e) => finish(e, true));
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const [sx, sy] = this._local(e);
      this.zoom(Math.pow(1.15, -e.deltaY / 100), sx, sy);
    }, { passive: false });
  }

  _local(e) {
    const r = this.canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  }

  // ------------------------------------------------------------------ drawing
  _draw() {
    this.dirty = false;
    const ctx = this.ctx;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = COLORS.outside;
    ctx.fillRect(0, 0, this.cssW, this.cssH);
    const s = this.view.scale;
    if (this.map) {
      const m = this.map;
      const [x, y] = this.toScreen(m.x0, m.y0 + m.h);  // image row 0 is the top (highest y)
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(m.img, x, y, m.w * s, m.h * s);
    }
    const L = this.layers;
    if (L.costmap) this._drawCostmap(ctx);
    if (L.grid) this._drawGrid(ctx);
    this._drawWaypoints(ctx);
    for (const overlay of this.overlays) overlay(ctx, this);
    if (L.plan) this._drawPath(ctx);
    this._drawTrail(ctx);
    if (L.laser) this._drawScan(ctx);
    if (L.particles) this._drawParticles(ctx);
    const st = this.state;
    if (st) {
      this._drawFootprint(ctx, st.pose, COLORS.robotFill, COLORS.robotLine);
      if (st.pose_estimate) {  // on top, dashed: visible even where it matches the truth
        ctx.setLineDash([5, 3]);
        this._drawFootprint(ctx, st.pose_estimate, null, COLORS.estimate);
        ctx.setLineDash([]);
      }
      if (st.goal && (st.goal_status === "active" || st.goal_status === "idle")) {
        this._drawArrow(ctx, st.goal.x, st.goal.y, st.goal.theta, COLORS.goal, 0.7);
      }
    }
    if (this.drag && this.drag.mode === "goal") {
      const d = this.drag;
      const len = Math.hypot(d.ex - d.sx, d.ey - d.sy);
      const th = len >= DRAG_MIN_PX ? Math.atan2(-(d.ey - d.sy), d.ex - d.sx)
        : (st ? Math.atan2(d.wy - st.pose.y, d.wx - st.pose.x) : 0);
      this._drawArrow(ctx, d.wx, d.wy, th, this.tool === "pose" ? COLORS.pose : COLORS.drag,
        Math.max(0.7, len / s));
    }
    if (this.cursor) {
      const c = this.cursor;
      this._drawArrow(ctx, c.x, c.y, c.theta, this.tool === "pose" ? COLORS.pose : COLORS.cursor, 0.7);
      const [x, y] = this.toScreen(c.x, c.y);
      ctx.strokeStyle = COLORS.cursor;
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.arc(x, y, 12, 0, 2 * Math.PI);
      ctx.stroke();
    }
    this._drawScaleBar(ctx);
  }

  _drawCostmap(ctx) {
    const c = this.costmap;
    if (!c) return;
    const [x, y] = this.toScreen(c.x0, c.y0 + c.h);
    ctx.save();
    ctx.globalAlpha = 0.7;  // RViz's default costmap alpha
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(c.img, x, y, c.w * this.view.scale, c.h * this.view.scale);
    ctx.restore();
  }

  _drawGrid(ctx) {
    // 1 m cells aligned with the world origin, over the visible part of the view.
    const [wx0, wy1] = this.toWorld(0, 0);
    const [wx1, wy0] = this.toWorld(this.cssW, this.cssH);
    if (this.view.scale < 4) return;  // a 1 m grid denser than 4 px is noise
    ctx.strokeStyle = COLORS.grid;
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let gx = Math.ceil(wx0); gx <= wx1; gx++) {
      const [sx] = this.toScreen(gx, 0);
      ctx.moveTo(Math.round(sx) + 0.5, 0); ctx.lineTo(Math.round(sx) + 0.5, this.cssH);
    }
    for (let gy = Math.ceil(wy0); gy <= wy1; gy++) {
      const [, sy] = this.toScreen(0, gy);
      ctx.moveTo(0, Math.round(sy) + 0.5); ctx.lineTo(this.cssW, Math.round(sy) + 0.5);
    }
    ctx.stroke();
  }

  _drawParticles(ctx) {
    const len = Math.max(6, Math.min(14, 0.15 * this.view.scale));
    ctx.strokeStyle = COLORS.particle;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    for (const [x, y, th] of this.particles) {
      const [sx, sy] = this.toScreen(x, y);
      ctx.moveTo(sx, sy);
      ctx.lineTo(sx + len * Math.cos(th), sy - len * Math.sin(th));
    }
    ctx.stroke();
  }

  _drawWaypoints(ctx) {
    ctx.font = "bold 12px DejaVu Sans, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (const [name, wp] of Object.entries(this.waypoints)) {
      const [x, y] = this.toScreen(wp.x, wp.y);
      const r = Math.max(7, 0.18 * this.view.scale);
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.strokeStyle = COLORS.waypoint;
      ctx.lineWidth = 2;
      ctx.stroke();
      ctx.fillStyle = COLORS.waypoint;
      ctx.fillText(name, x, y);
    }
  }

  _drawPath(ctx) {
    if (!this.path || this.path.length < 2) return;
    const st = this.state;
    if (st && !(st.goal_status === "active")) return;
    ctx.beginPath();
    this.path.forEach(([x, y], i) => {
      const [sx, sy] = this.toScreen(x, y);
      if (i === 0) ctx.moveTo(sx, sy); else ctx.lineTo(sx, sy);
    });
    ctx.strokeStyle = COLORS.path;
    ctx.lineWidth = 3;
    ctx.lineJoin = "round";
    ctx.stroke();
  }

  _drawTrail(ctx) {
    if (this.trail.length < 2) return;
    ctx.beginPath();
    this.trail.forEach(([x, y], i) => {
      const [sx, sy] = this.toScreen(x, y);
      if (i === 0) ctx.moveTo(sx, sy); else ctx.lineTo(sx, sy);
    });
    ctx.strokeStyle = COLORS.trail;
    ctx.lineWidth = 2;
    ctx.setLineDash([4, 4]);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  _drawScan(ctx) {
    if (!this.scan) return;
    const { pts, n } = this.scan;
    const size = Math.max(2.5, Math.min(5, 0.04 * this.view.scale));
    const h = size / 2;
    ctx.fillStyle = COLORS.laser;
    for (let i = 0; i < n; i++) {
      const [x, y] = this.toScreen(pts[2 * i], pts[2 * i + 1]);
      ctx.fillRect(x - h, y - h, size, size);
    }
  }

  _drawFootprint(ctx, pose, fill, stroke) {
    const c = Math.cos(pose.theta);
    const s = Math.sin(pose.theta);
    ctx.beginPath();
    FOOTPRINT.forEach(([fx, fy], i) => {
      const [sx, sy] = this.toScreen(pose.x + c * fx - s * fy, pose.y + s * fx + c * fy);
      if (i === 0) ctx.moveTo(sx, sy); else ctx.lineTo(sx, sy);
    });
    ctx.closePath();
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    ctx.strokeStyle = stroke;
    ctx.lineWidth = 2;
    ctx.stroke();
    // Heading: from the centre to beyond the front edge.
    const [x0, y0] = this.toScreen(pose.x, pose.y);
    const reach = Math.max(0.4, 16 / this.view.scale);
    const [x1, y1] = this.toScreen(pose.x + c * reach, pose.y + s * reach);
    ctx.beginPath();
    ctx.moveTo(x0, y0);
    ctx.lineTo(x1, y1);
    ctx.lineWidth = 2.5;
    ctx.stroke();
  }

  _drawArrow(ctx, x, y, theta, color, lengthM) {
    const len = Math.max(22, lengthM * this.view.scale);
    const [sx, sy] = this.toScreen(x, y);
    const ex = sx + len * Math.cos(theta);
    const ey = sy - len * Math.sin(theta);
    const head = Math.min(14, len * 0.4);
    ctx.strokeStyle = color;
    ctx.fillStyle = color;
    ctx.lineWidth = 4;
    ctx.lineCap = "round";
    ctx.beginPath();
    ctx.moveTo(sx, sy);
    ctx.lineTo(ex, ey);
    ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(ex, ey);
    for (const side of [-1, 1]) {
      const a = -theta + Math.PI + side * 0.45;
      ctx.lineTo(ex + head * Math.cos(a), ey + head * Math.sin(a));
    }
    ctx.closePath();
    ctx.fill();
    ctx.beginPath();
    ctx.arc(sx, sy, 5, 0, 2 * Math.PI);
    ctx.fill();
    ctx.lineCap = "butt";
  }

  _drawScaleBar(ctx) {
    const target = 100 / this.view.scale;  // metres in ~100 px
    const steps = [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50];
    const m = steps.find((v) => v >= target) || 50;
    const px = m * this.view.scale;
    const x = 12;
    const y = 20;
    ctx.strokeStyle = "#dde3ea";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(x, y); ctx.lineTo(x + px, y);
    ctx.moveTo(x, y - 4); ctx.lineTo(x, y + 4);
    ctx.moveTo(x + px, y - 4); ctx.lineTo(x + px, y + 4);
    ctx.stroke();
    ctx.fillStyle = "#dde3ea";
    ctx.font = "12px DejaVu Sans, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    ctx.fillText(`${m} m`, x, y + 6);
  }
}

function wrap(a) { return Math.atan2(Math.sin(a), Math.cos(a)); }

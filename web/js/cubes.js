// A Shepard-Metzler cube figure (mental-rotation card) drawn on a 2D canvas: unit cubes at
// integer positions, rotated by the card's 3x3 matrix about its centre, orthographic view along
// -z, hidden faces culled and the rest painted back to front with simple Lambert shading.

const FACES = [
  // [normal, four corner offsets of the unit cube centred on the cube position]
  [[1, 0, 0], [[0.5, -0.5, -0.5], [0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5]]],
  [[-1, 0, 0], [[-0.5, -0.5, -0.5], [-0.5, -0.5, 0.5], [-0.5, 0.5, 0.5], [-0.5, 0.5, -0.5]]],
  [[0, 1, 0], [[-0.5, 0.5, -0.5], [-0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.5, 0.5, -0.5]]],
  [[0, -1, 0], [[-0.5, -0.5, -0.5], [0.5, -0.5, -0.5], [0.5, -0.5, 0.5], [-0.5, -0.5, 0.5]]],
  [[0, 0, 1], [[-0.5, -0.5, 0.5], [0.5, -0.5, 0.5], [0.5, 0.5, 0.5], [-0.5, 0.5, 0.5]]],
  [[0, 0, -1], [[-0.5, -0.5, -0.5], [-0.5, 0.5, -0.5], [0.5, 0.5, -0.5], [0.5, -0.5, -0.5]]],
];
const LIGHT = normalise([0.4, 0.6, 0.7]);

function normalise(v) {
  const n = Math.hypot(...v) || 1;
  return v.map((x) => x / n);
}

function mul(R, v) {
  return [0, 1, 2].map((i) => R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2]);
}

/** Visible faces of a figure: {pts: [[x, y, z] x4], shade} in the rotated frame. */
export function figureFaces(fig) {
  const cubes = fig.cubes || [];
  const R = fig.rotation || [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  const c = fig.centre || [0, 0, 0];
  const occupied = new Set(cubes.map((p) => p.join(",")));
  const faces = [];
  for (const p of cubes) {
    for (const [n, corners] of FACES) {
      if (occupied.has([p[0] + n[0], p[1] + n[1], p[2] + n[2]].join(","))) continue;
      const nr = mul(R, n);
      if (nr[2] <= 1e-9) continue;  // facing away from the viewer
      const pts = corners.map((o) => mul(R, [p[0] + o[0] - c[0], p[1] + o[1] - c[1],
        p[2] + o[2] - c[2]]));
      const shade = 0.35 + 0.65 * Math.max(0, nr[0] * LIGHT[0] + nr[1] * LIGHT[1] + nr[2] * LIGHT[2]);
      faces.push({ pts, shade, z: pts.reduce((s, q) => s + q[2], 0) / 4 });
    }
  }
  faces.sort((a, b) => a.z - b.z);  // far first
  return faces;
}

/** Draw a figure into a canvas, scaled to fit. */
export function drawFigure(canvas, fig) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  ctx.clearRect(0, 0, w, h);
  const faces = figureFaces(fig);
  if (!faces.length) return;
  let r = 0;
  for (const f of faces) for (const q of f.pts) r = Math.max(r, Math.abs(q[0]), Math.abs(q[1]));
  const s = (0.45 * Math.min(w, h)) / (r || 1);
  ctx.lineJoin = "round";
  for (const f of faces) {
    ctx.beginPath();
    f.pts.forEach((q, i) => {
      const x = w / 2 + s * q[0];
      const y = h / 2 - s * q[1];
      if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    });
    ctx.closePath();
    const g = Math.round(70 + 150 * f.shade);
    ctx.fillStyle = `rgb(${Math.round(g * 0.75)}, ${Math.round(g * 0.85)}, ${g})`;
    ctx.fill();
    ctx.strokeStyle = "#0b0e12";
    ctx.lineWidth = 1.5;
    ctx.stroke();
  }
}

// BOIR intent on the map: each candidate goal gets a disc whose size and label show the posterior
// probability that the operator is heading for it; the most probable one is filled. Drawn as a
// MapView overlay from state.intent (FOLLOWUPS.md section 4).

const COLOR = "rgb(20, 184, 166)";

export class IntentOverlay {
  constructor(map) {
    this.map = map;
    this.intent = null;
    map.overlays.push((ctx, view) => this.draw(ctx, view));
  }

  update(s) {
    const next = s.intent || null;
    if (JSON.stringify(next) !== JSON.stringify(this.intent)) {
      this.intent = next;
      this.map.dirty = true;
    }
  }

  draw(ctx, view) {
    const it = this.intent;
    if (!it || !it.goals) return;
    ctx.save();
    ctx.font = "bold 11px DejaVu Sans, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    for (const g of it.goals) {
      const [x, y] = view.toScreen(g.x, g.y);
      const r = 6 + 22 * Math.sqrt(Math.max(0, g.p));
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.globalAlpha = g.name === it.most_probable ? 0.35 : 0.12;
      ctx.fillStyle = COLOR;
      ctx.fill();
      ctx.globalAlpha = 1;
      ctx.strokeStyle = COLOR;
      ctx.lineWidth = g.name === it.airm_goal ? 3 : 1.5;
      ctx.stroke();
      ctx.fillStyle = COLOR;
      ctx.fillText(`${g.name} ${(100 * g.p).toFixed(0)}%`, x + r + 3, y);
    }
    ctx.restore();
  }
}

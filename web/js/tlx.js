// NASA-TLX after a study trial: the server's `task_prompt` of kind `tlx` carries the form
// (six scales 0..100 in steps of 5 with their anchors, the 15 pairs), the URL to submit to and a
// one-time token for this trial. The answer is validated again by the server (422 + message).

const el = (tag, cls, text) => {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
};

export class TlxDialog {
  constructor(root = document.body) {
    this.root = root;
    this.box = null;
    this.prompt = null;
  }

  /** Show the questionnaire of a `tlx` prompt (replaces an open one). */
  show(prompt) {
    this.hide();
    this.prompt = prompt;
    const form = prompt.form || {};
    const scales = form.scales || [];
    const pairs = form.pairs || [];
    const box = el("div", "tlx-overlay");
    box.id = "tlx";
    box.setAttribute("role", "dialog");
    box.setAttribute("aria-labelledby", "tlx-title");
    const card = el("form", "tlx-card");
    card.autocomplete = "off";
    card.append(el("h2", "", "Workload of the trial you just finished"));
    card.firstChild.id = "tlx-title";
    card.append(el("p", "muted", "NASA Task Load Index. Move every slider to the point that "
      + "matches your experience; each has 21 steps (0 to 100 in steps of 5)."));

    this.sliders = {};
    for (const s of scales) {
      const row = el("div", "tlx-scale untouched");
      row.dataset.scale = s.name;
      const head = el("div", "tlx-head");
      head.append(el("b", "", s.title), el("span", "tlx-value muted", "not rated"));
      const input = el("input");
      input.type = "range";
      input.min = String(form.min ?? 0);
      input.max = String(form.max ?? 100);
      input.step = String(form.step ?? 5);
      input.value = "50";
      input.name = s.name;
      input.setAttribute("aria-label", `${s.title}: ${s.question}`);
      input.setAttribute("aria-valuetext", "not rated");
      const mark = () => {
        row.classList.remove("untouched");
        head.lastChild.textContent = input.value;
        input.removeAttribute("aria-valuetext");
        this._update();
      };
      input.addEventListener("input", mark);
      input.addEventListener("change", mark);
      input.addEventListener("pointerup", mark);  // a click on the (hidden) middle knob too
      const anchors = el("div", "tlx-anchors small muted");
      anchors.append(el("span", "", s.low), el("span", "", s.high));
      row.append(head, el("div", "tlx-question", s.question), input, anchors);
      card.append(row);
      this.sliders[s.name] = { input, row };
    }

    this.choices = new Map();
    if (pairs.length) {
      const det = el("details", "tlx-pairs");
      det.append(el("summary", "", `Optional: ${pairs.length} comparisons — which contributed `
        + "more to your workload?"));
      const titles = Object.fromEntries(scales.map((s) => [s.name, s.title]));
      const order = pairs.map((p, i) => [Math.random(), p, i]).sort((a, b) => a[0] - b[0]);
      for (const [, [a, b], i] of order) {
        const row = el("div", "tlx-pair");
        for (const name of (Math.random() < 0.5 ? [a, b] : [b, a])) {
          const btn = el("button", "btn small", titles[name] || name);
          btn.type = "button";
          btn.dataset.choice = name;
          btn.addEventListener("click", () => {
            this.choices.set(i, { a, b, choice: name });
            for (const x of row.children) x.setAttribute("aria-pressed", String(x === btn));
            this._update();
          });
          row.append(btn);
        }
        det.append(row);
      }
      card.append(det);
    }
    this.status = el("p", "error");
    this.status.setAttribute("role", "alert");
    this.submitBtn = el("button", "btn primary", "Submit");
    this.submitBtn.type = "submit";
    const bar = el("div", "tlx-submit");
    bar.append(this.status, this.submitBtn);
    card.append(bar);
    card.addEventListener("submit", (e) => { e.preventDefault(); this.submit(); });
    box.append(card);
    this.root.append(box);
    this.box = box;
    this._update();
  }

  _update() {
    const left = Object.values(this.sliders).filter((s) => s.row.classList.contains("untouched"));
    const pairsTotal = ((this.prompt && this.prompt.form && this.prompt.form.pairs) || []).length;
    const partial = this.choices.size > 0 && this.choices.size < pairsTotal;
    this.submitBtn.disabled = left.length > 0 || partial;
    this.status.className = "muted small";
    this.status.textContent = left.length ? `${left.length} scale(s) not rated yet`
      : partial ? `${pairsTotal - this.choices.size} comparison(s) left (answer all or none)` : "";
  }

  /** The answer as the server expects it ({ratings, pairs?}). */
  answer() {
    const ratings = {};
    for (const [name, s] of Object.entries(this.sliders)) ratings[name] = Number(s.input.value);
    const out = { ratings };
    if (this.choices.size) out.pairs = [...this.choices.values()];
    return out;
  }

  async submit() {
    const p = this.prompt;
    if (!p) return;
    this.submitBtn.disabled = true;
    try {
      const r = await fetch(p.submit, {
        method: "POST",
        headers: { "Content-Type": "application/json", Authorization: `Bearer ${p.token}` },
        body: JSON.stringify(this.answer()),
      });
      const body = await r.json().catch(() => ({}));
      if (!r.ok) throw new Error(body.message || body.detail || r.statusText);
      const card = this.box.querySelector(".tlx-card");
      card.replaceChildren(el("h2", "", "Thank you"),
        el("p", "muted", "Your answers were saved. Please wait for the experimenter."));
      setTimeout(() => this.hide(), 4000);
    } catch (err) {
      this.status.className = "error";
      this.status.textContent = `not saved: ${err.message || err}`;
      this.submitBtn.disabled = false;
    }
  }

  hide() {
    if (this.box) this.box.remove();
    this.box = null;
    this.prompt = null;
  }
}

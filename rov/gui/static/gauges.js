// Gauges: a value and a sparkline of its recent history (canvas 2D, no library).
const HISTORY = 300; // samples (about 30 s at 10 Hz)

// Canvas sizes come from a ResizeObserver, never from clientWidth inside draw(): reading layout right after
// the page wrote text forces a synchronous layout of the whole page (the event log included), once per gauge
// per state. That was half the page's CPU, and on a loaded machine it starved the page's own timers.
const sizes = new ResizeObserver((entries) => {
  for (const e of entries) {
    const g = e.target.gauge;
    const box = e.contentBoxSize && e.contentBoxSize[0];
    g.w = Math.round(box ? box.inlineSize : e.contentRect.width) || 150;
    g.h = Math.round(box ? box.blockSize : e.contentRect.height) || 26;
    g.sized = false;
    g.draw();
  }
});

export class Gauge {
  constructor(parent, id, name, unit, digits, opts = {}) {
    this.digits = digits;
    this.opts = opts;
    this.hist = [];
    this.w = 150;
    this.h = 26;
    this.sized = false; // the canvas's pixel size matches (w, h)
    this.root = document.createElement("div");
    this.root.className = "gauge";
    this.root.id = `gauge-${id}`;
    this.root.innerHTML = `<div class="name">${name}</div><div><span class="val">–</span><span class="unit">${unit}</span></div><canvas></canvas>`;
    parent.appendChild(this.root);
    this.val = this.root.querySelector(".val");
    this.canvas = this.root.querySelector("canvas");
    this.canvas.gauge = this;
    sizes.observe(this.canvas);
  }

  // a new value: text and history now, the sparkline when the page next paints (draw)
  set(v, alarm = false) {
    this.root.classList.toggle("alarm", !!alarm);
    const text = v === null || v === undefined ? "–" : v.toFixed(this.digits);
    if (this.val.textContent !== text) this.val.textContent = text;
    if (text === "–") return;
    this.root.dataset.value = String(v);
    this.hist.push(v);
    if (this.hist.length > HISTORY) this.hist.shift();
    this.dirty = true;
  }

  draw() {
    this.dirty = false;
    const c = this.canvas, w = this.w, h = this.h;
    if (!this.sized) { c.width = w; c.height = h; this.sized = true; } // a resize clears the canvas: only on change
    const ctx = c.getContext("2d");
    ctx.clearRect(0, 0, w, h);
    if (this.hist.length < 2) return;
    let lo = this.opts.min ?? Math.min(...this.hist), hi = this.opts.max ?? Math.max(...this.hist);
    if (hi - lo < 1e-6) { hi += 0.5; lo -= 0.5; }
    ctx.strokeStyle = "#3aa0ff";
    ctx.lineWidth = 1.2;
    ctx.beginPath();
    this.hist.forEach((v, i) => {
      const x = (i / (HISTORY - 1)) * w, y = h - 2 - ((v - lo) / (hi - lo)) * (h - 4);
      i ? ctx.lineTo(x, y) : ctx.moveTo(x, y);
    });
    ctx.stroke();
    if (this.opts.line !== undefined && this.opts.line !== null) {
      const y = h - 2 - ((this.opts.line - lo) / (hi - lo)) * (h - 4);
      ctx.strokeStyle = "#e5484d";
      ctx.setLineDash([3, 2]);
      ctx.beginPath();
      ctx.moveTo(0, y);
      ctx.lineTo(w, y);
      ctx.stroke();
      ctx.setLineDash([]);
    }
  }
}

// Gauges: a value and a sparkline of its recent history (canvas 2D, no library).
const HISTORY = 300; // samples (about 30 s at 10 Hz)

export class Gauge {
  constructor(parent, id, name, unit, digits, opts = {}) {
    this.digits = digits;
    this.opts = opts;
    this.hist = [];
    this.root = document.createElement("div");
    this.root.className = "gauge";
    this.root.id = `gauge-${id}`;
    this.root.innerHTML = `<div class="name">${name}</div><div><span class="val">–</span><span class="unit">${unit}</span></div><canvas></canvas>`;
    parent.appendChild(this.root);
    this.val = this.root.querySelector(".val");
    this.canvas = this.root.querySelector("canvas");
  }

  set(v, alarm = false) {
    this.root.classList.toggle("alarm", !!alarm);
    if (v === null || v === undefined) {
      this.val.textContent = "–";
      return;
    }
    this.val.textContent = v.toFixed(this.digits);
    this.root.dataset.value = String(v);
    this.hist.push(v);
    if (this.hist.length > HISTORY) this.hist.shift();
    this.draw();
  }

  draw() {
    const c = this.canvas, ctx = c.getContext("2d");
    const w = (c.width = c.clientWidth || 150), h = (c.height = c.clientHeight || 26);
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
    }
  }
}

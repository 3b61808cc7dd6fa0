// The map: SVG in local north/east metres, north up (x = east, y = -north). No tiles, no WebGL.
const NS = "http://www.w3.org/2000/svg";

function el(tag, attrs, parent) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

const xy = (p) => [p.east, -p.north];
const deg = (rad) => (rad * 180) / Math.PI;

export class MapView {
  constructor(svg) {
    this.svg = svg;
    this.view = { cx: 0, cy: 0, w: 60 };
    this.follow = true;
    this.trackPts = [];
    this.trackDrawn = 0; // how many of trackPts the polyline has
    this.extent = null; // [minx, miny, maxx, maxy] of the static map
    this.last = null; // latest vehicle position, [x, y]
    this.waypoints = [];
    this.onClick = null;
    this.onMove = null;
    this.onWaypointsEdited = null; // (waypoints) after a drag or a delete
    this.wpDrag = null; // index of the waypoint being dragged
    this.justDragged = false;
    svg.addEventListener("click", (ev) => {
      if (this.justDragged) { this.justDragged = false; return; } // the end of a drag is no new click
      const p = this.toWorld(ev);
      if (this.onClick) this.onClick(p);
    });
    window.addEventListener("mousemove", (ev) => {
      if (this.wpDrag === null) return;
      const p = this.toWorld(ev);
      Object.assign(this.waypoints[this.wpDrag], p);
      this.setWaypoints(this.waypoints);
      this.justDragged = true;
    });
    window.addEventListener("mouseup", () => {
      if (this.wpDrag === null) return;
      this.wpDrag = null;
      if (this.onWaypointsEdited) this.onWaypointsEdited(this.waypoints);
    });
    svg.addEventListener("mousemove", (ev) => this.onMove && this.onMove(this.toWorld(ev)));
    svg.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      this.zoom(ev.deltaY > 0 ? 1.2 : 1 / 1.2);
    }, { passive: false });
    let drag = null;
    svg.addEventListener("mousedown", (ev) => { if (ev.button === 1 || ev.shiftKey) drag = [ev.clientX, ev.clientY]; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", (ev) => {
      if (!drag) return;
      const s = this.view.w / svg.clientWidth;
      this.view.cx -= (ev.clientX - drag[0]) * s;
      this.view.cy -= (ev.clientY - drag[1]) * s;
      drag = [ev.clientX, ev.clientY];
      this.setFollow(false);
      this.apply();
    });
    this.apply();
  }

  // a click's position in local metres: {north, east}
  toWorld(ev) {
    const pt = this.svg.createSVGPoint();
    pt.x = ev.clientX;
    pt.y = ev.clientY;
    const w = pt.matrixTransform(this.svg.getScreenCTM().inverse());
    return { north: -w.y, east: w.x };
  }

  apply() {
    const ar = this.svg.clientHeight / Math.max(1, this.svg.clientWidth) || 0.6;
    const w = this.view.w, h = w * ar;
    this.svg.setAttribute("viewBox", `${this.view.cx - w / 2} ${this.view.cy - h / 2} ${w} ${h}`);
  }

  zoom(f) {
    this.view.w = Math.min(2000, Math.max(4, this.view.w * f));
    this.apply();
  }

  setFollow(on) {
    this.follow = on;
    document.getElementById("btn-follow").classList.toggle("on", on);
  }

  fitAll() {
    const xs = [], ys = [];
    const add = ([x, y]) => { xs.push(x); ys.push(y); };
    if (this.extent) { add([this.extent[0], this.extent[1]]); add([this.extent[2], this.extent[3]]); }
    for (const p of this.trackPts) add(p);
    if (this.last) add(this.last);
    for (const w of this.waypoints) add(xy(w));
    if (!xs.length) return;
    const minx = Math.min(...xs), maxx = Math.max(...xs), miny = Math.min(...ys), maxy = Math.max(...ys);
    const ar = this.svg.clientHeight / Math.max(1, this.svg.clientWidth) || 0.6;
    this.view.cx = (minx + maxx) / 2;
    this.view.cy = (miny + maxy) / 2;
    this.view.w = Math.max(10, (maxx - minx) + 8, ((maxy - miny) + 8) / ar);
    this.setFollow(false);
    this.apply();
  }

  // the scenario's fixed things: obstacles (with safety circles), dock, vessel, site, end, operations
  setStatic(m) {
    const g = document.getElementById("layer-static");
    g.replaceChildren();
    const pts = [];
    for (const op of m.operations || []) {
      if (op.kind === "mapping") {
        el("polyline", { class: "mapping", points: op.points.map(([n, e]) => `${e},${-n}`).join(" ") }, g);
        op.points.forEach(([n, e]) => pts.push([e, -n]));
      } else {
        el("circle", { class: "sampling", cx: op.east, cy: -op.north, r: op.radius }, g);
        pts.push([op.east, -op.north]);
      }
    }
    for (const o of m.obstacles || []) {
      el("circle", { class: "safety", cx: o.east, cy: -o.north, r: o.radius }, g);
      el("circle", { class: "obstacle", cx: o.east, cy: -o.north, r: o.diameter / 2, "data-id": o.id }, g);
      pts.push([o.east, -o.north]);
    }
    if (m.vessel) {
      const [x, y] = xy(m.vessel);
      el("path", { class: "vessel", d: `M ${x - 1.5} ${y - 0.6} L ${x + 1.5} ${y - 0.6} L ${x + 1} ${y + 0.6} L ${x - 1} ${y + 0.6} Z` }, g);
      el("text", { class: "label", x: x + 1.8, y: y }, g).textContent = "vessel";
      pts.push([x, y]);
    }
    if (m.dock) {
      const [x, y] = xy(m.dock);
      el("rect", { class: "dock", x: x - 0.8, y: y - 0.8, width: 1.6, height: 1.6 }, g);
      el("text", { class: "label", x: x + 1.1, y: y }, g).textContent = "dock";
      pts.push([x, y]);
    }
    if (m.operation_site) {
      const [x, y] = xy(m.operation_site);
      el("path", { class: "site", d: `M ${x - 1} ${y - 1} L ${x + 1} ${y + 1} M ${x - 1} ${y + 1} L ${x + 1} ${y - 1}` }, g);
      el("text", { class: "label", x: x + 1.2, y: y }, g).textContent = "site";
      pts.push([x, y]);
    }
    if (m.target) {
      const [x, y] = xy(m.target);
      el("circle", { class: "site", cx: x, cy: y, r: 0.7 }, g);
      el("text", { class: "label", x: x + 1.0, y: y }, g).textContent = "target";
      pts.push([x, y]);
    }
    this.endEl = null;
    if (m.end) this.setEnd(m.end);
    if (m.end) pts.push(xy(m.end));
    if (pts.length) {
      const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
      this.extent = [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
    }
  }

  setEnd(p) {
    const g = document.getElementById("layer-static");
    if (!this.endEl) {
      this.endEl = el("g", { id: "end-point" }, g);
      el("circle", { class: "endpt", r: 0.6 }, this.endEl);
      el("text", { class: "label", x: 0.9, y: 0 }, this.endEl).textContent = "end";
    }
    const [x, y] = xy(p);
    this.endEl.setAttribute("transform", `translate(${x} ${y})`);
    this.endEl.dataset.north = p.north;
    this.endEl.dataset.east = p.east;
  }

  pose(id, p) {
    const g = document.getElementById(id);
    if (!p) { g.classList.add("hidden"); return; }
    g.classList.remove("hidden");
    const [x, y] = xy(p);
    g.setAttribute("transform", `translate(${x} ${y}) rotate(${deg(p.heading || 0)})`);
    g.dataset.north = p.north.toFixed(3);
    g.dataset.east = p.east.toFixed(3);
    g.dataset.heading = deg(p.heading || 0).toFixed(1);
  }

  // a state's track points (incremental: every message's, whether or not the page renders it)
  addTrack(track) {
    if (track.full) { this.trackPts = []; this.trackDrawn = 0; }
    for (const [, n, e] of track.points) this.trackPts.push([e, -n]);
  }

  update(st) {
    // the polyline grows point by point: re-serialising up to 20,000 points into its attribute every state
    // made the browser re-parse them all each time
    const line = document.getElementById("track").points;
    if (this.trackDrawn === 0) line.clear(); // a new track (addTrack resets the count on a full one)
    for (; this.trackDrawn < this.trackPts.length; this.trackDrawn++) {
      const q = this.svg.createSVGPoint();
      [q.x, q.y] = this.trackPts[this.trackDrawn];
      line.appendItem(q);
    }
    this.pose("vehicle-true", st.truth);
    this.pose("vehicle-est", st.nav);
    const sp = document.getElementById("setpoint");
    if (st.setpoint) {
      sp.classList.remove("hidden");
      sp.setAttribute("transform", `translate(${st.setpoint.east} ${-st.setpoint.north})`);
    } else sp.classList.add("hidden");
    const on = document.getElementById("obstacle-now");
    if (st.obstacle) {
      on.classList.remove("hidden");
      on.setAttribute("cx", st.obstacle.east);
      on.setAttribute("cy", -st.obstacle.north);
      on.setAttribute("r", st.obstacle.radius);
    } else on.classList.add("hidden");
    const gd = document.getElementById("layer-detected");
    if (gd.childElementCount !== 2 * st.detected.length) {
      gd.replaceChildren();
      for (const d of st.detected) {
        el("circle", { class: "detected-safety", cx: d.east, cy: -d.north, r: d.radius }, gd);
        el("circle", { class: "detected", cx: d.east, cy: -d.north, r: d.diameter / 2 }, gd);
      }
    }
    const v = st.nav || st.truth;
    if (v) {
      this.last = xy(v);
      if (this.follow) {
        const [x, y] = this.last;
        const margin = this.view.w * 0.25;
        if (Math.abs(x - this.view.cx) > margin || Math.abs(y - this.view.cy) > margin * 0.6) {
          this.view.cx = x;
          this.view.cy = y;
          this.apply();
        }
      }
    }
  }

  propose(p) {
    const g = document.getElementById("proposal");
    if (!p) { g.classList.add("hidden"); return; }
    g.classList.remove("hidden");
    g.setAttribute("transform", `translate(${p.east} ${-p.north})`);
  }

  // the last A* path Frigg planned (sampling, homing, docking), local metres
  setPath(pts) {
    document.getElementById("astar").setAttribute("points", pts.map((p) => `${p.east},${-p.north}`).join(" "));
  }

  setWaypoints(wps) {
    this.waypoints = wps;
    const g = document.getElementById("layer-waypoints");
    g.replaceChildren();
    wps.forEach((w, i) => {
      const c = el("g", { class: "wp", transform: `translate(${w.east} ${-w.north})`, "data-index": i }, g);
      c.addEventListener("mousedown", (ev) => { // drag to move
        if (ev.button !== 0) return;
        ev.stopPropagation();
        this.wpDrag = i;
      });
      c.addEventListener("contextmenu", (ev) => { // right click to delete
        ev.preventDefault();
        this.waypoints.splice(i, 1);
        this.setWaypoints(this.waypoints);
        if (this.onWaypointsEdited) this.onWaypointsEdited(this.waypoints);
      });
      el("circle", { r: 0.55 }, c);
      el("text", {}, c).textContent = String(i + 1);
    });
    document.getElementById("wp-line").setAttribute("points", wps.map((w) => `${w.east},${-w.north}`).join(" "));
  }
}

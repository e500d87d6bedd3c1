// The floor plan: one SVG, storey-frame metres inside a single transformed group, so pan and
// zoom only rewrite one attribute whatever the number of features. Strokes and corner dots use
// non-scaling strokes, so they keep their pixel size at every zoom.

import { bounds, distance2 } from "./wkt.js";

const SVGNS = "http://www.w3.org/2000/svg";

function el(name, attrs = {}) {
  const e = document.createElementNS(SVGNS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

const f3 = (v) => (Math.round(v * 1000) / 1000).toString();
const ring = (pts) => pts.map(([x, y], i) => `${i ? "L" : "M"}${f3(x)} ${f3(y)}`).join("");

/** SVG path data for parsed WKT: lines, closed rings, and zero-length round-capped dots. */
export function pathData(g) {
  const parts = [];
  for (const [x, y] of g.points) parts.push(`M${f3(x)} ${f3(y)}h0`);
  for (const l of g.lines) parts.push(ring(l));
  for (const p of g.polygons) for (const r of p) parts.push(`${ring(r)}Z`);
  return parts.join("");
}

export class Plan {
  constructor(svg, onPick) {
    this.svg = svg;
    this.onPick = onPick;
    this.view = { s: 20, tx: 0, ty: 0 };
    this.root = el("g", { id: "plan-root" });
    this.layers = {};
    for (const name of ["sel", "map", "cmp", "run"]) {
      this.layers[name] = el("g", { id: `plan-${name}` });
      this.root.appendChild(this.layers[name]);
    }
    svg.appendChild(this.root);
    this.paths = new Map(); // feature IRI -> <path>
    this.geoms = [];
    this.features = [];
    this.#wire();
  }

  /** Draw the storey's features; returns the number drawn. */
  drawFeatures(features) {
    const frag = document.createDocumentFragment();
    this.paths.clear();
    this.geoms = [];
    this.features = features;
    // Columns first, then faces, then corners on top, so the small things stay clickable.
    const order = { column: 0, wall_face: 1, corner: 2 };
    const sorted = [...features].sort((a, b) => (order[a.kind] ?? 3) - (order[b.kind] ?? 3));
    for (const f of sorted) {
      const p = el("path", { d: pathData(f.geom), "data-iri": f.iri, "data-el": f.element });
      if (f.elements && f.elements.length > 1) p.dataset.els = f.elements.join(" ");
      p.setAttribute("class", this.#classes(f));
      frag.appendChild(p);
      this.paths.set(f.iri, p);
      this.geoms.push(f.geom);
    }
    this.layers.map.replaceChildren(frag);
    this.fit();
    return sorted.length;
  }

  #classes(f) {
    const c = ["feat", `k-${f.kind}`];
    if (!f.on) c.push("off");
    if (f.glass) c.push("glass");
    if (f.status) c.push(`st-${f.status}`);
    return c.join(" ");
  }

  /** Re-style one feature after its state changed. */
  restyle(f) {
    const p = this.paths.get(f.iri);
    if (p) p.setAttribute("class", this.#classes(f));
  }

  /** Highlight an element's features with a halo drawn underneath, so their own colour (and
   * greyed state) stays visible. */
  select(elementIri) {
    const halo = [];
    if (elementIri) {
      for (const p of this.paths.values()) {
        if (p.dataset.el === elementIri || (p.dataset.els || "").split(" ").includes(elementIri)) {
          const h = p.cloneNode(false);
          h.setAttribute("class", `halo ${p.classList.contains("k-corner") ? "k-corner" : ""}`);
          h.removeAttribute("data-iri");
          halo.push(h);
        }
      }
    }
    this.layers.sel.replaceChildren(...halo);
    this.selected = elementIri;
  }

  /** Replace an overlay layer ("run" or "cmp") with new SVG children built by `build(add)`. */
  overlay(name, build) {
    const frag = document.createDocumentFragment();
    const add = (tag, attrs) => {
      const e = el(tag, attrs);
      frag.appendChild(e);
      return e;
    };
    build(add);
    this.layers[name].replaceChildren(frag);
  }

  fit() {
    const b = bounds(this.geoms);
    const w = this.svg.clientWidth || 800;
    const h = this.svg.clientHeight || 600;
    if (!b) {
      this.view = { s: 20, tx: w / 2, ty: h / 2 };
    } else {
      const bw = Math.max(b[2] - b[0], 1);
      const bh = Math.max(b[3] - b[1], 1);
      // Leave room for the tool row above and the time bar below.
      const s = 0.86 * Math.min(w / bw, (h - 60) / bh);
      this.view = { s, tx: w / 2 - s * (b[0] + b[2]) / 2, ty: h / 2 + s * (b[1] + b[3]) / 2 };
    }
    this.#apply();
  }

  /** Screen pixel -> storey metres. */
  toWorld(px, py) {
    const { s, tx, ty } = this.view;
    return [(px - tx) / s, (ty - py) / s];
  }

  /** The feature within `tolPx` screen pixels of a pixel (thin lines are hard to hit), or null. */
  nearest(px, py, tolPx) {
    const xy = this.toWorld(px, py);
    let best = null;
    let bd = (tolPx / this.view.s) ** 2;
    for (const f of this.features) {
      const d = distance2(f.geom, xy);
      if (d <= bd) {
        bd = d;
        best = f.iri;
      }
    }
    return best;
  }

  zoom(factor, px, py) {
    const [wx, wy] = this.toWorld(px, py);
    const s = Math.min(Math.max(this.view.s * factor, 0.05), 5000);
    this.view = { s, tx: px - s * wx, ty: py + s * wy };
    this.#apply();
  }

  #apply() {
    const { s, tx, ty } = this.view;
    // y up in the storey frame, y down on screen.
    this.root.setAttribute("transform", `matrix(${s} 0 0 ${-s} ${tx} ${ty})`);
    this.svg.dataset.scale = s.toFixed(3);
  }

  #wire() {
    const svg = this.svg;
    let drag = null;
    svg.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      const r = svg.getBoundingClientRect();
      this.zoom(Math.exp(-ev.deltaY * 0.0015), ev.clientX - r.left, ev.clientY - r.top);
    });
    svg.addEventListener("pointerdown", (ev) => {
      drag = { x: ev.clientX, y: ev.clientY, tx: this.view.tx, ty: this.view.ty, moved: false };
    });
    svg.addEventListener("pointermove", (ev) => {
      if (!drag) return;
      const dx = ev.clientX - drag.x;
      const dy = ev.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
      if (drag.moved) {
        this.view = { ...this.view, tx: drag.tx + dx, ty: drag.ty + dy };
        this.#apply();
      }
    });
    const end = () => {
      drag = null;
    };
    svg.addEventListener("pointerup", (ev) => {
      const wasDrag = drag && drag.moved;
      end();
      if (wasDrag) return;
      const p = ev.target.closest ? ev.target.closest("path.feat") : null;
      const r = svg.getBoundingClientRect();
      this.onPick(p ? p.dataset.iri : this.nearest(ev.clientX - r.left, ev.clientY - r.top, 8));
    });
    svg.addEventListener("pointerleave", end);
  }
}

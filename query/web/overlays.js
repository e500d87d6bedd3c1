// Run and comparison overlays. A run (blc:LocalizationRun, written by the localizer) gives the
// estimated path and its associations (blc:Association: a pose, a feature, a residual); a
// comparison (blc:Comparison, written by the mapping layer) gives each element's status and the
// unmodelled structure. The exact predicates are in VOCAB, the one place to change them.

import { pathData } from "./plan.js";
import { iri, select } from "./sparql.js";
import { closestPoint, parseWkt } from "./wkt.js";

const B = "https://w3id.org/bimloc#";
export const VOCAB = {
  run: `${B}LocalizationRun`,
  comparison: `${B}Comparison`,
  association: `${B}Association`,
  deviation: `${B}ElementDeviation`,
};

const $ = (id) => document.getElementById(id);
const f3 = (v) => (Math.round(v * 1000) / 1000).toString();

async function activities(cls) {
  return select(`SELECT ?a ?label ?complete ?time WHERE {
    ?a a ${iri(cls)} .
    OPTIONAL { ?a rdfs:label ?label } OPTIONAL { ?a blc:complete ?complete }
    OPTIONAL { ?a prov:startedAtTime ?time }
  } ORDER BY DESC(?time) ?a`);
}

function fill(sel, rows) {
  const seen = new Set();
  for (const r of rows) {
    if (seen.has(r.a)) continue;
    seen.add(r.a);
    const done = r.complete === "true";
    const o = new Option(`${r.label || r.a.split("/").pop()}${done ? "" : " (incomplete)"}`, r.a);
    sel.appendChild(o);
  }
}

// --- runs ------------------------------------------------------------------------------------
async function fetchRun(run) {
  const poses = await select(`SELECT ?pose ?t ?wkt WHERE {
    ?pose blc:ofRun ${iri(run)} ; blc:time ?t ; geo:asWKT ?wkt .
  } ORDER BY ?t`);
  const assoc = await select(`SELECT ?pose ?f ?r WHERE {
    ?a a blc:Association ; blc:ofRun ${iri(run)} ; blc:pose ?pose ; blc:feature ?f .
    OPTIONAL { ?a blc:residual ?r }
  }`);
  const path = [];
  const index = new Map();
  for (const p of poses) {
    const pt = parseWkt(p.wkt).points[0];
    if (!pt) continue;
    index.set(p.pose, path.length);
    path.push({ iri: p.pose, t: Number(p.t), xy: pt, assoc: [] });
  }
  for (const a of assoc) {
    const i = index.get(a.pose);
    if (i !== undefined) path[i].assoc.push({ f: a.f, r: a.r === undefined ? NaN : Number(a.r) });
  }
  return path;
}

// --- comparisons -----------------------------------------------------------------------------
async function fetchComparison(cmp) {
  const rows = await select(`SELECT ?d ?el ?status ?wkt ?dx ?dy WHERE {
    ?d a blc:ElementDeviation ; prov:wasGeneratedBy ${iri(cmp)} ; blc:status ?status .
    OPTIONAL { ?d blc:element ?el }
    OPTIONAL { ?d geo:hasGeometry/geo:asWKT ?wkt }
    OPTIONAL { ?d blc:offsetX ?dx ; blc:offsetY ?dy }
  }`);
  return rows.map((r) => ({
    element: r.el,
    status: r.status.split("#").pop(),
    geom: r.wkt ? parseWkt(r.wkt) : null,
    offset: r.dx !== undefined ? [Number(r.dx), Number(r.dy)] : null,
  }));
}

export function initOverlays({ plan, state, status, reopen }) {
  let path = null;
  let deviations = null;
  const timeInput = $("time");

  function drawRun() {
    if (!path) {
      plan.overlay("run", () => {});
      return;
    }
    const upto = Number(timeInput.value);
    const cur = path[upto];
    $("time-label").textContent = cur ? `t = ${cur.t.toFixed(2)} s · pose ${upto + 1}/${path.length} · ${cur.assoc.length} associations` : "";
    plan.overlay("run", (add) => {
      const pts = path.slice(0, upto + 1).map((p) => p.xy);
      if (pts.length) add("path", { class: "ov path", d: pts.map(([x, y], i) => `${i ? "L" : "M"}${f3(x)} ${f3(y)}`).join("") });
      if (!cur) return;
      const d = [];
      for (const a of cur.assoc) {
        const f = state.byIri.get(a.f);
        const end = f && closestPoint(f.geom, cur.xy);
        if (end) d.push(`M${f3(cur.xy[0])} ${f3(cur.xy[1])}L${f3(end[0])} ${f3(end[1])}`);
      }
      if (d.length) add("path", { class: "ov assoc", d: d.join("") });
      add("path", { class: "ov pose", d: `M${f3(cur.xy[0])} ${f3(cur.xy[1])}h0` });
    });
  }

  function drawComparison() {
    const byElement = new Map();
    for (const dv of deviations || []) if (dv.element) byElement.set(dv.element, dv);
    for (const f of state.features) {
      const dv = f.elements.map((e) => byElement.get(e)).find(Boolean);
      const st = deviations ? (dv ? dv.status : "unobserved") : null;
      if (f.status !== st) {
        f.status = st;
        plan.restyle(f);
      }
    }
    document.body.classList.toggle("has-cmp", Boolean(deviations));
    plan.overlay("cmp", (add) => {
      for (const dv of deviations || []) {
        if (dv.status === "unmodelled" && dv.geom) {
          add("path", { class: "ov unmodelled", d: pathData(dv.geom) });
        } else if (dv.status === "displaced" && dv.offset) {
          const f = state.features.find((x) => x.elements.includes(dv.element));
          const c = f && centroid(f.geom);
          if (c) add("path", { class: "ov arrow", d: arrow(c, dv.offset) });
        }
      }
    });
  }

  async function refresh() {
    const run = $("run").value;
    const cmp = $("comparison").value;
    path = run ? await fetchRun(run) : null;
    document.body.classList.toggle("has-run", Boolean(path));
    $("timebar").hidden = !path || !path.length;
    if (path) {
      timeInput.max = String(Math.max(path.length - 1, 0));
      timeInput.value = timeInput.max;
    }
    drawRun();
    deviations = cmp ? await fetchComparison(cmp) : null;
    drawComparison();
  }

  async function loadPickers() {
    fill($("run"), await activities(VOCAB.run));
    fill($("comparison"), await activities(VOCAB.comparison));
    const onChange = () =>
      refresh()
        .then(reopen)
        .catch((err) => status(err.message, true));
    $("run").addEventListener("change", onChange);
    $("comparison").addEventListener("change", onChange);
    timeInput.addEventListener("input", drawRun);
  }

  /** Association counts and mean |residual| per feature for the chosen run, or null. */
  function runStats() {
    const run = $("run").value;
    if (!run) return null;
    return async (features) => {
      if (!features.length) return new Map();
      const values = features.map(iri).join(" ");
      const rows = await select(`SELECT ?f (COUNT(?a) AS ?n) (AVG(ABS(?r)) AS ?mean) WHERE {
        VALUES ?f { ${values} }
        ?a a blc:Association ; blc:ofRun ${iri(run)} ; blc:feature ?f .
        OPTIONAL { ?a blc:residual ?r }
      } GROUP BY ?f`);
      return new Map(rows.map((r) => [r.f, { count: Number(r.n), mean: Number(r.mean ?? NaN) }]));
    };
  }

  return { loadPickers, refresh, runStats };
}

function centroid(g) {
  const pts = [...g.points, ...g.lines.flat(), ...g.polygons.flatMap((p) => p[0] || [])];
  if (!pts.length) return null;
  const s = pts.reduce((a, p) => [a[0] + p[0], a[1] + p[1]], [0, 0]);
  return [s[0] / pts.length, s[1] / pts.length];
}

function arrow([x, y], [dx, dy]) {
  const ex = x + dx;
  const ey = y + dy;
  const L = Math.hypot(dx, dy) || 1;
  const ux = dx / L;
  const uy = dy / L;
  const h = Math.min(0.3, L * 0.4);
  const l = [ex - h * (ux - 0.5 * uy), ey - h * (uy + 0.5 * ux)];
  const r = [ex - h * (ux + 0.5 * uy), ey - h * (uy - 0.5 * ux)];
  return `M${f3(x)} ${f3(y)}L${f3(ex)} ${f3(ey)}M${f3(l[0])} ${f3(l[1])}L${f3(ex)} ${f3(ey)}L${f3(r[0])} ${f3(r[1])}`;
}

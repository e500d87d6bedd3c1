// Run and comparison overlays, read from what the localizer and the comparison write:
//  - a run (blc:LocalizationRun, localizer/writeback.py): one blc:Association per measurement,
//    prov:wasGeneratedBy the run, with the keyframe's estimate (blc:scanIndex, blc:poseX/Y/Yaw),
//    blc:ofFeature, blc:residual (whitened) and blc:inlier: the path is the keyframes' estimates;
//  - a comparison (blc:Comparison, mapping/writeback.py): one blc:ElementDeviation per element
//    (blc:deviationOf, blc:status, blc:offsetX/Y) and unmodelled structure as geometries.
// Runs and comparisons without the catalog's blc:complete marker are listed as incomplete.

import { pathData } from "./plan.js";
import { iri, PREFIXES, select } from "./sparql.js";
import { closestPoint, parseWkt } from "./wkt.js";

const $ = (id) => document.getElementById(id);
const f3 = (v) => (Math.round(v * 1000) / 1000).toString();
const ARROW_SCALE = 5; // displacements are centimetres on a plan of tens of metres

async function activities(cls, storey) {
  // Runs name their storey with blc:inStorey, comparisons with prov:used.
  return select(`SELECT ?a ?time ?complete WHERE {
    ?a a ${iri(cls)} ; blc:inStorey|prov:used ${iri(storey)} .
    OPTIONAL { ?a prov:startedAtTime ?time }
    OPTIONAL { ?a blc:complete ?complete }
  } ORDER BY DESC(?time) ?a`);
}

function fill(sel, rows) {
  sel.replaceChildren(new Option("(none)", ""));
  const seen = new Set();
  for (const r of rows) {
    if (seen.has(r.a)) continue;
    seen.add(r.a);
    const name = decodeURIComponent(r.a.split("/").pop());
    const when = r.time ? ` · ${r.time.slice(0, 16).replace("T", " ")}` : "";
    sel.appendChild(new Option(`${name}${when}${r.complete === "true" ? "" : " (incomplete)"}`, r.a));
  }
}

// --- runs ------------------------------------------------------------------------------------
async function fetchRun(run) {
  const rows = await select(`SELECT ?i ?x ?y ?f ?r ?inlier WHERE {
    ?a a blc:Association ; prov:wasGeneratedBy ${iri(run)} ; blc:scanIndex ?i ;
       blc:poseX ?x ; blc:poseY ?y ; blc:ofFeature ?f .
    OPTIONAL { ?a blc:residual ?r } OPTIONAL { ?a blc:inlier ?inlier }
  }`);
  const byScan = new Map();
  for (const r of rows) {
    const i = Number(r.i);
    let p = byScan.get(i);
    if (!p) {
      p = { scan: i, xy: [Number(r.x), Number(r.y)], assoc: [] };
      byScan.set(i, p);
    }
    p.assoc.push({ f: r.f, r: r.r === undefined ? NaN : Number(r.r), inlier: r.inlier !== "false" });
  }
  return [...byScan.values()].sort((a, b) => a.scan - b.scan);
}

// --- comparisons -----------------------------------------------------------------------------
async function fetchComparison(cmp) {
  const rows = await select(`SELECT ?d ?el ?status ?wkt ?dx ?dy ?coverage WHERE {
    ?d a blc:ElementDeviation ; prov:wasGeneratedBy ${iri(cmp)} ; blc:status ?status .
    OPTIONAL { ?d blc:deviationOf ?el }
    OPTIONAL { ?d geo:hasGeometry/geo:asWKT ?wkt }
    OPTIONAL { ?d blc:offsetX ?dx ; blc:offsetY ?dy }
    OPTIONAL { ?d blc:coverage ?coverage }
  }`);
  return rows.map((r) => ({
    element: r.el,
    status: r.status.replace(PREFIXES.blc, ""),
    geom: r.wkt ? parseWkt(r.wkt) : null,
    offset: r.dx !== undefined ? [Number(r.dx), Number(r.dy)] : null,
    coverage: r.coverage === undefined ? null : Number(r.coverage),
  }));
}

function centroid(g) {
  const pts = [...g.points, ...g.lines.flat(), ...g.polygons.flatMap((p) => p[0] || [])];
  if (!pts.length) return null;
  const s = pts.reduce((a, p) => [a[0] + p[0], a[1] + p[1]], [0, 0]);
  return [s[0] / pts.length, s[1] / pts.length];
}

function arrow([x, y], [dx, dy]) {
  const ex = x + ARROW_SCALE * dx;
  const ey = y + ARROW_SCALE * dy;
  const L = Math.hypot(ex - x, ey - y) || 1;
  const ux = (ex - x) / L;
  const uy = (ey - y) / L;
  const h = Math.min(0.4, L * 0.4);
  const l = [ex - h * (ux - 0.5 * uy), ey - h * (uy + 0.5 * ux)];
  const r = [ex - h * (ux + 0.5 * uy), ey - h * (uy - 0.5 * ux)];
  return `M${f3(x)} ${f3(y)}L${f3(ex)} ${f3(ey)}M${f3(l[0])} ${f3(l[1])}L${f3(ex)} ${f3(ey)}L${f3(r[0])} ${f3(r[1])}`;
}

export function initOverlays({ plan, state, status, reopen }) {
  let path = null;
  let deviations = null;
  const timeInput = $("time");

  function drawRun() {
    if (!path) {
      plan.overlay("run", () => {});
      delete $("plan").dataset.runPoses;
      return;
    }
    const upto = Number(timeInput.value);
    const cur = path[upto];
    const all = $("all-assoc").checked;
    $("time-label").textContent = cur
      ? `keyframe ${upto + 1}/${path.length} (scan ${cur.scan}) · ${cur.assoc.length} associations`
      : "";
    let segments = 0;
    plan.overlay("run", (add) => {
      const pts = path.slice(0, upto + 1).map((p) => p.xy);
      if (pts.length) add("path", { class: "ov path", d: pts.map(([x, y], i) => `${i ? "L" : "M"}${f3(x)} ${f3(y)}`).join("") });
      const lines = { in: [], out: [] };
      for (const p of all ? path.slice(0, upto + 1) : cur ? [cur] : []) {
        for (const a of p.assoc) {
          const f = state.byIri.get(a.f);
          const end = f && closestPoint(f.geom, p.xy);
          if (end) lines[a.inlier ? "in" : "out"].push(`M${f3(p.xy[0])} ${f3(p.xy[1])}L${f3(end[0])} ${f3(end[1])}`);
        }
      }
      segments = lines.in.length + lines.out.length;
      if (lines.in.length) add("path", { class: "ov assoc", d: lines.in.join("") });
      if (lines.out.length) add("path", { class: "ov assoc outlier", d: lines.out.join("") });
      if (cur) add("path", { class: "ov pose", d: `M${f3(cur.xy[0])} ${f3(cur.xy[1])}h0` });
    });
    const svg = $("plan");
    svg.dataset.runPoses = String(path.length);
    svg.dataset.runLines = String(segments);
  }

  function drawComparison() {
    const byElement = new Map();
    for (const dv of deviations || []) if (dv.element) byElement.set(dv.element, dv);
    for (const f of state.features) {
      // The comparison judges wall faces and columns; a corner joins several elements.
      const dv = f.kind === "corner" ? null : f.elements.map((e) => byElement.get(e)).find(Boolean);
      const st = dv ? dv.status : null;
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
          for (const f of state.features) {
            if (f.kind === "corner" || !f.elements.includes(dv.element)) continue;
            const c = centroid(f.geom);
            if (c) add("path", { class: "ov arrow", d: arrow(c, dv.offset) });
          }
        }
      }
    });
    const counts = {};
    for (const dv of deviations || []) counts[dv.status] = (counts[dv.status] || 0) + 1;
    $("plan").dataset.comparison = JSON.stringify(counts);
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

  /** Fill the run and comparison pickers with those made on the storey. */
  async function loadPickers(storey) {
    const [runs, cmps] = await Promise.all([
      activities(`${PREFIXES.blc}LocalizationRun`, storey),
      activities(`${PREFIXES.blc}Comparison`, storey),
    ]);
    fill($("run"), runs);
    fill($("comparison"), cmps);
  }

  const onChange = () =>
    refresh()
      .then(reopen)
      .catch((err) => status(err.message, true));
  $("run").addEventListener("change", onChange);
  $("comparison").addEventListener("change", onChange);
  timeInput.addEventListener("input", drawRun);
  $("all-assoc").addEventListener("change", drawRun);

  /** Per feature of the chosen run: association count, mean |residual| (sigma), inlier share. */
  function runStats() {
    const run = $("run").value;
    if (!run) return null;
    return async (features) => {
      if (!features.length) return new Map();
      const rows = await select(`SELECT ?f (COUNT(?a) AS ?n) (AVG(ABS(?r)) AS ?mean) (SUM(?in) AS ?inliers) WHERE {
        VALUES ?f { ${features.map(iri).join(" ")} }
        ?a a blc:Association ; prov:wasGeneratedBy ${iri(run)} ; blc:ofFeature ?f .
        OPTIONAL { ?a blc:residual ?r }
        OPTIONAL { ?a blc:inlier ?ok } BIND(IF(COALESCE(?ok, true), 1, 0) AS ?in)
      } GROUP BY ?f`);
      return new Map(rows.map((r) => [r.f, { count: Number(r.n), mean: Number(r.mean ?? NaN), inliers: Number(r.inliers) }]));
    };
  }

  /** The chosen comparison's verdict on an element, or null. */
  function deviation(element) {
    return (deviations || []).find((d) => d.element === element) || null;
  }

  return { loadPickers, refresh, runStats, deviation };
}

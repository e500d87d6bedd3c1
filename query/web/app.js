// The page's wiring: storey picker -> plan, clicks -> panel, token -> feature switches, run and
// comparison pickers -> overlays. State lives in this module only; the update token is held in a
// variable (never in the URL, storage or a cookie) and forgotten on reload.

import { initOverlays } from "./overlays.js";
import { showElement } from "./panel.js";
import { Plan } from "./plan.js";
import { HttpError, iri, post, select } from "./sparql.js";
import { initSparqlBox } from "./sparqlbox.js";
import { parseWkt } from "./wkt.js";

const KINDS = {
  "https://w3id.org/bimloc#WallFaceFeature": "wall_face",
  "https://w3id.org/bimloc#CornerFeature": "corner",
  "https://w3id.org/bimloc#ColumnFeature": "column",
};

const state = {
  token: null, // the update token, in memory only
  storey: null,
  features: [], // [{iri, kind, geom, element, elements, on, glass, status}]
  byIri: new Map(),
  selected: null,
};

const $ = (id) => document.getElementById(id);

function hint() {
  const p = document.createElement("p");
  p.className = "hint";
  p.textContent = "Click a wall, column or corner on the plan.";
  return p;
}

function status(text, error = false) {
  const s = $("status");
  s.textContent = text;
  s.className = error ? "error" : "";
}

// --- read-only / token ------------------------------------------------------------------------
function setMode() {
  const writable = state.token !== null;
  const mode = $("mode");
  mode.className = writable ? "writable" : "readonly";
  mode.textContent = writable ? "Updates enabled" : "Read-only";
  mode.title = writable
    ? "The token is held in this tab's memory only; reload or 'Forget token' drops it."
    : "Without the update token nothing on this page can change the store.";
  $("token-form").hidden = writable;
  $("token-forget").hidden = !writable;
  document.body.classList.toggle("writable", writable);
  for (const b of document.querySelectorAll("button.toggle")) b.disabled = !writable;
  if (state.selected) openElement(state.selected);
}

function initToken() {
  $("token-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const t = $("token").value.trim();
    $("token").value = "";
    if (!t) return;
    // Check the token with a switch request that selects nothing: the server checks the token
    // before it reads the selection, so 401/403 means refused and anything else accepted.
    try {
      await post("/api/features/disable", { features: [] }, t);
    } catch (err) {
      if (err instanceof HttpError && (err.status === 401 || err.status === 403)) {
        status(
          err.status === 403 ? "This server is read-only (started without an update token)." : "The server refused that token.",
          true,
        );
        return;
      }
    }
    state.token = t;
    setMode();
    status("Token accepted; held in this tab's memory only.");
  });
  $("token-forget").addEventListener("click", () => {
    state.token = null;
    setMode();
    status("Token forgotten: read-only.");
  });
  setMode();
}

// --- storeys and features ---------------------------------------------------------------------
async function loadStoreys() {
  const rows = await select(`SELECT ?storey ?label ?elev WHERE {
    ?storey a bot:Storey ; blc:crs ?crs .
    OPTIONAL { ?storey rdfs:label ?label } OPTIONAL { ?storey blc:elevation ?elev }
  } ORDER BY ?elev ?label`);
  const sel = $("storey");
  sel.replaceChildren();
  const seen = new Set();
  const unique = rows.filter((r) => !seen.has(r.storey) && seen.add(r.storey));
  // Several models may share storey names: then the model (from the IRI scheme) tells them apart.
  const counts = new Map();
  for (const r of unique) counts.set(r.label, (counts.get(r.label) || 0) + 1);
  for (const r of unique) {
    const model = (/\/model\/([^/]+)\//.exec(r.storey) || [])[1];
    const name = r.label || r.storey;
    const o = document.createElement("option");
    o.value = r.storey;
    o.textContent = counts.get(r.label) > 1 && model ? `${name} (${model})` : name;
    sel.appendChild(o);
  }
  if (!rows.length) {
    sel.appendChild(new Option("(no storeys in the store)", ""));
    status("The store holds no map (ingest a model first).", true);
  }
  return rows.length;
}

async function fetchFeatures(storey) {
  const rows = await select(`SELECT ?f ?kind ?wkt ?el ?glass ?on ?off WHERE {
    ?f blc:inStorey ${iri(storey)} ; a ?kind ; blc:represents ?el ; geo:hasGeometry/geo:asWKT ?wkt .
    VALUES ?kind { blc:WallFaceFeature blc:CornerFeature blc:ColumnFeature }
    OPTIONAL { ?el blc:isGlass ?glass }
    BIND(EXISTS { ?f blc:perceivable_by blc:lidar2d } AS ?on)
    BIND(EXISTS { ?f blc:disabled_for blc:lidar2d } AS ?off)
  }`);
  const byIri = new Map();
  for (const r of rows) {
    let f = byIri.get(r.f);
    if (!f) {
      let geom;
      try {
        geom = parseWkt(r.wkt);
      } catch (err) {
        console.warn(`feature ${r.f}: ${err.message}`);
        continue;
      }
      f = { iri: r.f, kind: KINDS[r.kind], geom, elements: [], on: r.on === "true", disabled: r.off === "true", glass: false };
      byIri.set(r.f, f);
    }
    if (!f.elements.includes(r.el)) f.elements.push(r.el);
    if (r.glass === "true") f.glass = true;
  }
  for (const f of byIri.values()) {
    f.elements.sort();
    f.element = f.elements[0];
  }
  return byIri;
}

async function showStorey(storey) {
  state.storey = storey;
  state.selected = null;
  $("element").replaceChildren(hint());
  if (!storey) return;
  const t0 = performance.now();
  status("loading storey…");
  state.byIri = await fetchFeatures(storey);
  state.features = [...state.byIri.values()];
  const tq = performance.now();
  const n = plan.drawFeatures(state.features);
  // Let the browser lay out and paint before stopping the clock.
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  const t1 = performance.now();
  const ms = Math.round(t1 - t0);
  const svg = $("plan");
  svg.dataset.features = String(n);
  svg.dataset.firstDrawMs = String(ms);
  svg.dataset.queryMs = String(Math.round(tq - t0));
  console.info(`bimloc first draw: ${n} features in ${ms} ms (query ${Math.round(tq - t0)} ms)`);
  const walls = state.features.filter((f) => f.kind === "wall_face").length;
  $("plan-info").textContent = `${n} features (${walls} wall faces) · drawn in ${ms} ms`;
  status("");
  await overlays.loadPickers(storey);
  await overlays.refresh();
}

// --- element panel and switches ------------------------------------------------------------------
async function pick(featureIri) {
  const f = featureIri && state.byIri.get(featureIri);
  if (!f) {
    state.selected = null;
    plan.select(null);
    return;
  }
  await openElement(f.element);
}

let panelRequest = 0;

async function openElement(element) {
  state.selected = element;
  plan.select(element);
  const mine = ++panelRequest;
  try {
    await showElement($("element"), element, {
      current: () => mine === panelRequest, // a later click wins over a slow answer
      features: state.features,
      writable: state.token !== null,
      toggle,
      runStats: overlays.runStats(),
      deviation: overlays.deviation(element),
    });
  } catch (err) {
    status(`could not load the element: ${err.message}`, true);
  }
}

async function toggle(features, action) {
  if (state.token === null) {
    status("Read-only: enter the update token first.", true);
    return;
  }
  let changed;
  try {
    const res = await post(`/api/features/${action}`, { features: features.map((f) => f.iri), sensor: "lidar2d" }, state.token);
    changed = Array.isArray(res.features) ? res.features.length : null;
  } catch (err) {
    if (err instanceof HttpError && (err.status === 401 || err.status === 403)) {
      state.token = null;
      setMode();
      status(`The server refused the token (${err.message}); read-only again.`, true);
    } else {
      status(`could not ${action}: ${err.message}`, true);
    }
    return;
  }
  // Read the state back from the store rather than trusting the click.
  const fresh = await fetchFeatures(state.storey);
  for (const [k, g] of fresh) {
    const old = state.byIri.get(k);
    if (old && (old.on !== g.on || old.disabled !== g.disabled)) {
      old.on = g.on;
      old.disabled = g.disabled;
      plan.restyle(old);
    }
  }
  // Say what the server changed (recorded with PROV, undoable with `bimloc features undo`).
  status(changed === 0 ? `Nothing to ${action}: no selected feature was in that state.` : `${changed ?? features.length} feature(s) ${action}d.`);
  if (state.selected) await openElement(state.selected);
}

// --- start ------------------------------------------------------------------------------------
const plan = new Plan($("plan"), (featureIri) => {
  pick(featureIri).catch((err) => status(err.message, true));
});
const overlays = initOverlays({ plan, state, status, reopen: () => state.selected && openElement(state.selected) });

async function main() {
  initToken();
  $("fit").addEventListener("click", () => plan.fit());
  const center = (f) => {
    const svg = $("plan");
    plan.zoom(f, svg.clientWidth / 2, svg.clientHeight / 2);
  };
  $("zoom-in").addEventListener("click", () => center(1.25));
  $("zoom-out").addEventListener("click", () => center(0.8));
  $("storey").addEventListener("change", (ev) => showStorey(ev.target.value).catch((e) => status(e.message, true)));
  initSparqlBox(() => state.token);
  try {
    if (await loadStoreys()) await showStorey($("storey").value);
  } catch (err) {
    status(`cannot reach the endpoint: ${err.message}`, true);
  }
  document.body.dataset.ready = "1";
}

main();

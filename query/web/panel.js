// The element panel: what the map says about the clicked element, its ifcOWL property sets,
// its features (with the perceivable_by switch when a token is held), and what the chosen run did
// with it.

import { iri, select } from "./sparql.js";

const IFC_NS = "http://standards.buildingsmart.org/IFC/";

function h(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== false && v !== undefined && v !== null) e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

function table(rows) {
  return h(
    "table",
    {},
    rows.map(([k, v, id]) => h("tr", {}, h("th", {}, k), h("td", id ? { id } : {}, v ?? ""))),
  );
}

export async function elementInfo(element) {
  const e = iri(element);
  const [info] = await select(`SELECT ?cls ?gid ?label ?glass ?type WHERE {
    OPTIONAL { ${e} blc:ifcClass ?cls } OPTIONAL { ${e} blc:globalId ?gid }
    OPTIONAL { ${e} rdfs:label ?label } OPTIONAL { ${e} blc:isGlass ?glass }
    OPTIONAL { ${e} a ?type FILTER(STRSTARTS(STR(?type), "${IFC_NS}")) }
  } LIMIT 1`);
  return info || {};
}

/** Property sets from the ifcOWL graph, in IFCtoRDF's form for IFC2X3 and IFC4 alike. */
export async function propertySets(element, ifcType) {
  if (!ifcType || !ifcType.includes("#")) return [];
  const ns = ifcType.slice(0, ifcType.indexOf("#") + 1);
  const ifc = (local) => iri(ns + local);
  return select(`SELECT ?psetName ?name ?value ?valueNode WHERE {
    ?rel ?ro ${iri(element)} ; ${ifc("relatingPropertyDefinition_IfcRelDefinesByProperties")} ?pset .
    VALUES ?ro { ${ifc("relatedObjects_IfcRelDefines")} ${ifc("relatedObjects_IfcRelDefinesByProperties")} }
    ?pset ${ifc("hasProperties_IfcPropertySet")} ?prop .
    OPTIONAL { ?pset ${ifc("name_IfcRoot")}/express:hasString ?psetName }
    OPTIONAL { ?prop ${ifc("name_IfcProperty")}/express:hasString ?name }
    OPTIONAL { ?prop ${ifc("nominalValue_IfcPropertySingleValue")} ?valueNode .
      OPTIONAL { ?valueNode express:hasString|express:hasDouble|express:hasInteger|express:hasBoolean|express:hasLogical ?value } }
  } ORDER BY ?psetName ?name LIMIT 500`);
}

function psetTable(rows) {
  if (!rows.length) return h("p", { class: "hint" }, "No property sets in the ifcOWL graph.");
  const local = (v) => (v ? v.slice(Math.max(v.lastIndexOf("#"), v.lastIndexOf("/")) + 1) : "");
  return h(
    "table",
    { id: "psets" },
    h("tr", {}, h("th", {}, "set"), h("th", {}, "property"), h("th", {}, "value")),
    rows.map((r) =>
      h("tr", {}, h("td", {}, r.psetName || ""), h("td", {}, r.name || ""), h("td", {}, r.value ?? local(r.valueNode))),
    ),
  );
}

function runSummary(feats, stats) {
  let n = 0;
  let kept = 0;
  let sum = 0;
  for (const f of feats) {
    const s = stats.get(f.iri);
    if (!s) continue;
    n += s.count;
    kept += s.inliers;
    if (Number.isFinite(s.mean)) sum += s.mean * s.count;
  }
  return n
    ? `Chosen run: associated ${n} times (${kept} kept by the robust optimiser), mean |residual| ${(sum / n).toFixed(2)} σ.`
    : "Chosen run: never associated.";
}

function deviationRows(dv) {
  if (!dv) return [];
  const rows = [["Comparison", dv.status, "el-status"]];
  if (dv.offset) rows.push(["Offset", `${dv.offset.map((v) => (v * 100).toFixed(1)).join(", ")} cm (x, y)`]);
  if (dv.coverage !== null) rows.push(["Coverage", `${Math.round(dv.coverage * 100)} %`]);
  return rows;
}

function kindSummary(feats) {
  const n = {};
  for (const f of feats) n[f.kind] = (n[f.kind] || 0) + 1;
  const off = feats.filter((f) => !f.on).length;
  const parts = Object.entries(n).map(([k, c]) => `${c} ${k.replace("_", " ")}${c > 1 ? "s" : ""}`);
  return `${parts.join(", ")}${off ? ` · ${off} not perceivable` : ""}`;
}

/**
 * Render the panel for one element. `ctx` gives the features loaded for the storey, whether a
 * token is held, the toggle callback, the run statistics (null without a run), the chosen
 * comparison's verdict (null without one) and `current()`, false once a later click took over.
 */
export async function showElement(box, element, ctx) {
  box.replaceChildren(h("p", { class: "hint" }, "loading…"));
  const info = await elementInfo(element);
  const feats = ctx.features.filter((f) => f.elements.includes(element));
  const psets = await propertySets(element, info.type).catch((err) => {
    console.warn("property sets:", err);
    return [];
  });
  const stats = ctx.runStats ? await ctx.runStats(feats.map((f) => f.iri)) : null;
  if (ctx.current && !ctx.current()) return;
  // A switch button, present even when read-only (disabled, saying why) so the page is honest
  // about what it could do with a token.
  const button = (label, list, action, attrs = {}) =>
    h(
      "button",
      {
        type: "button",
        class: "toggle",
        disabled: !ctx.writable,
        title: ctx.writable ? "" : "read-only: enter the update token to switch features",
        onclick: () => ctx.toggle(list, action),
        ...attrs,
      },
      label,
    );
  const featRows = feats.map((f) => {
    const s = stats && stats.get(f.iri);
    const [state, btn] = f.on
      ? ["perceivable", button("Disable", [f], "disable", { "data-iri": f.iri })]
      : f.disabled
        ? ["disabled", button("Enable", [f], "enable", { "data-iri": f.iri })]
        : ["not perceivable (rules)", ""];
    return h(
      "tr",
      { class: f.on ? "on" : "off", "data-iri": f.iri },
      h("td", {}, f.kind.replace("_", " ")),
      h("td", { class: "state" }, state),
      h("td", { class: "run" }, s ? `${s.count}× · |r| ${s.mean.toFixed(2)}σ · ${s.inliers} kept` : stats ? "0×" : ""),
      h("td", {}, btn),
    );
  });
  const on = feats.filter((f) => f.on);
  const off = feats.filter((f) => f.disabled);
  const whole = h(
    "p",
    { class: "switches" },
    on.length ? button(`Disable element (${on.length})`, on, "disable", { id: "el-disable" }) : "",
    off.length ? button(`Enable element (${off.length})`, off, "enable", { id: "el-enable" }) : "",
    ctx.writable ? "" : h("span", { class: "hint" }, " read-only: enter the update token to switch"),
  );
  box.replaceChildren(
    h("h3", {}, info.label || info.cls || "element"),
    table([
      ["IFC class", info.cls || (info.type || "").split("#").pop()],
      ["Name", info.label],
      ["GlobalId", info.gid, "el-gid"],
      ["IRI", h("code", {}, element)],
      ["Glass", info.glass === "true" ? "yes" : "no"],
      ...deviationRows(ctx.deviation),
    ]),
    h("h3", {}, `Features (${feats.length})`),
    whole,
    stats ? h("p", { class: "hint", id: "run-summary" }, runSummary(feats, stats)) : "",
    // Long lists (a facade wall has dozens of faces and corners) start folded.
    h("details", { open: feats.length <= 8 }, h("summary", {}, kindSummary(feats)), h("table", { id: "features" }, featRows)),
    h("h3", {}, `Property sets (${new Set(psets.map((r) => r.psetName)).size})`),
    psetTable(psets),
  );
}

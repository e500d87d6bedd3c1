// Talking to `bimloc serve`: SPARQL 1.1 protocol queries on /sparql and the small JSON routes.
// Queries only: nothing here can send a SPARQL update. The one write the page makes (switching
// a feature's perceivable_by) goes through `post` with the token the user typed, as a Bearer header.

export const PREFIXES = {
  blc: "https://w3id.org/bimloc#",
  geo: "http://www.opengis.net/ont/geosparql#",
  bot: "https://w3id.org/bot#",
  rdf: "http://www.w3.org/1999/02/22-rdf-syntax-ns#",
  rdfs: "http://www.w3.org/2000/01/rdf-schema#",
  prov: "http://www.w3.org/ns/prov#",
  xsd: "http://www.w3.org/2001/XMLSchema#",
  express: "https://w3id.org/express#",
  sosa: "http://www.w3.org/ns/sosa/",
};

export const PROLOGUE = Object.entries(PREFIXES)
  .map(([p, ns]) => `PREFIX ${p}: <${ns}>\n`)
  .join("");

/** An IRI as SPARQL text; refuses anything that could break out of <...>. */
export function iri(value) {
  if (typeof value !== "string" || !value || /[\s<>"{}|^`\\\u0000-\u0020]/.test(value)) {
    throw new Error(`not an IRI: ${String(value).slice(0, 80)}`);
  }
  return `<${value}>`;
}

/** A plain string literal as SPARQL text, escaped. */
export function literal(value) {
  const s = String(value)
    .replace(/\\/g, "\\\\")
    .replace(/"/g, '\\"')
    .replace(/\n/g, "\\n")
    .replace(/\r/g, "\\r");
  return `"${s}"`;
}

export class HttpError extends Error {
  constructor(status, text) {
    super(`${status}: ${text}`);
    this.status = status;
  }
}

async function check(resp) {
  if (!resp.ok) {
    let text = await resp.text();
    try {
      const j = JSON.parse(text);
      text = j.error || j.detail || j.message || text;
    } catch {
      /* plain text body */
    }
    throw new HttpError(resp.status, text.slice(0, 500));
  }
  return resp;
}

/** Run a SPARQL query; returns {vars, rows, boolean} with rows as {var: {type, value, ...}}. */
export async function query(text) {
  const resp = await check(
    await fetch("/sparql", {
      method: "POST",
      headers: {
        "Content-Type": "application/x-www-form-urlencoded",
        // Solutions as JSON; CONSTRUCT/DESCRIBE results as Turtle (shown as text).
        Accept: "application/sparql-results+json, text/turtle;q=0.9",
      },
      body: new URLSearchParams({ query: text }),
    }),
  );
  const type = resp.headers.get("Content-Type") || "";
  if (!type.includes("json")) return { vars: [], rows: [], text: await resp.text() };
  const j = await resp.json();
  if ("boolean" in j) return { vars: ["boolean"], rows: [], boolean: j.boolean };
  return { vars: j.head.vars, rows: j.results.bindings };
}

/** SELECT with the standard prefixes; rows flattened to {var: value string}. */
export async function select(body) {
  const res = await query(PROLOGUE + body);
  return res.rows.map((r) => Object.fromEntries(Object.entries(r).map(([k, v]) => [k, v.value])));
}

export async function getJson(path) {
  return (await check(await fetch(path, { headers: { Accept: "application/json" } }))).json();
}

/** POST JSON with the update token as a Bearer header (never in the URL). */
export async function post(path, payload, token) {
  const headers = { "Content-Type": "application/json", Accept: "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  const resp = await check(
    await fetch(path, { method: "POST", headers, body: JSON.stringify(payload) }),
  );
  const type = resp.headers.get("Content-Type") || "";
  return type.includes("json") ? resp.json() : resp.text();
}

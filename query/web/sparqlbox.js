// The SPARQL box: YASGUI (vendored under /web/vendor/yasgui, loaded as the global `Yasgui`)
// on this server's /sparql, with the example queries served by /api/queries. Queries go with
// the update token when the user has typed one (held by app.js in memory only), so a token
// holder can run updates here too; without it the server refuses them. YASGUI's own storage
// of tabs and queries is off: nothing of a session, token included, outlives the page.

import { getJson } from "./sparql.js";

const SELF = `${location.origin}/sparql`;

function resultState(root, tab) {
  // Selenium and people both read the outcome from the box's data attributes.
  const yasr = tab.getYasr();
  const res = yasr && yasr.results;
  const failed = !res || res.hasError();
  root.dataset.state = failed ? "error" : "done";
  const bindings = res && typeof res.getBindings === "function" ? res.getBindings() : null;
  root.dataset.rows = String(bindings ? bindings.length : 0);
}

export async function initSparqlBox(getToken) {
  const root = document.getElementById("yasgui");
  const select = document.getElementById("examples");
  const info = document.getElementById("sparql-info");
  const yasgui = new window.Yasgui(root, {
    persistenceId: null,
    populateFromUrl: false,
    copyEndpointOnNewTab: true,
    autofocus: false,
    requestConfig: {
      endpoint: SELF,
      method: "POST",
      headers: () => {
        const t = getToken();
        return t ? { Authorization: `Bearer ${t}` } : {};
      },
    },
    endpointCatalogueOptions: { getData: () => [{ endpoint: SELF }], keys: [] },
    yasqe: {
      persistenceId: null,
      value: "SELECT ?s ?p ?o WHERE { ?s ?p ?o } LIMIT 20",
      resizeable: true,
      editorHeight: "220px",
    },
    yasr: { persistenceId: null },
  });
  yasgui.on("query", () => {
    root.dataset.state = "running";
    info.textContent = "running…";
  });
  yasgui.on("queryResponse", (_y, tab) => {
    // YASGUI announces the response before it hands it to the result view: read it after
    setTimeout(() => {
      resultState(root, tab);
      info.textContent = root.dataset.state === "done" ? `${root.dataset.rows} row(s)` : "error";
    }, 0);
  });
  let examples = [];
  try {
    examples = await getJson("/api/queries");
  } catch (err) {
    info.textContent = `no example queries (${err.message})`;
  }
  for (const [i, q] of examples.entries()) {
    const o = document.createElement("option");
    o.value = String(i);
    o.textContent = q.title ? `${q.name}: ${q.title}` : q.name;
    select.appendChild(o);
  }
  select.addEventListener("change", () => {
    const q = examples[Number(select.value)];
    if (q) yasgui.getTab().getYasqe().setValue(q.text);
  });
  window.bimlocYasgui = yasgui; // for the browser tests and the console
  return yasgui;
}

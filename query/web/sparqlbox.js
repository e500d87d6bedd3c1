// The SPARQL box: example queries served by /api/queries, results as a table. It only ever
// sends queries (the /sparql query form); updates are not possible from here.

import { getJson, query } from "./sparql.js";

function cell(term) {
  const td = document.createElement("td");
  if (!term) return td;
  if (term.type === "uri") {
    const code = document.createElement("code");
    code.textContent = term.value;
    td.appendChild(code);
  } else {
    td.textContent = term.value;
    if (term.datatype) td.title = term.datatype;
  }
  return td;
}

export function renderTable(box, res) {
  box.replaceChildren();
  if (res.text !== undefined) {
    const pre = document.createElement("pre");
    pre.textContent = res.text;
    box.appendChild(pre);
    return;
  }
  if (res.boolean !== undefined) {
    const p = document.createElement("p");
    p.textContent = `ASK: ${res.boolean}`;
    box.appendChild(p);
    return;
  }
  const table = document.createElement("table");
  const head = table.createTHead().insertRow();
  for (const v of res.vars) {
    const th = document.createElement("th");
    th.textContent = v;
    head.appendChild(th);
  }
  const body = table.createTBody();
  for (const r of res.rows) {
    const tr = body.insertRow();
    for (const v of res.vars) tr.appendChild(cell(r[v]));
  }
  box.appendChild(table);
}

export async function initSparqlBox() {
  const select = document.getElementById("examples");
  const text = document.getElementById("sparql-text");
  const box = document.getElementById("sparql-results");
  const info = document.getElementById("sparql-info");
  const run = document.getElementById("sparql-run");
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
    if (q) text.value = q.text;
  });
  run.addEventListener("click", async () => {
    info.textContent = "running…";
    box.dataset.state = "running";
    const t0 = performance.now();
    try {
      const res = await query(text.value);
      renderTable(box, res);
      const n = res.text !== undefined ? res.text.split("\n").filter((l) => l.trim()).length : res.boolean !== undefined ? 1 : res.rows.length;
      info.textContent = `${n} ${res.text !== undefined ? "line" : "row"}(s) in ${Math.round(performance.now() - t0)} ms`;
      box.dataset.rows = String(n);
      box.dataset.state = "done";
    } catch (err) {
      box.replaceChildren();
      const pre = document.createElement("p");
      pre.className = "error";
      pre.textContent = err.message;
      box.appendChild(pre);
      info.textContent = "error";
      box.dataset.state = "error";
    }
  });
}

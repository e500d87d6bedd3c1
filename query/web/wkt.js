// GeoSPARQL wktLiteral -> plain coordinate arrays. The map stores storey-frame metres, so a tiny
// parser for the 2D simple-feature types is all the page needs (no library to download).

/** Strip the optional "<crs-iri> " prefix of a geo:wktLiteral. */
export function splitCrs(literal) {
  const s = literal.trim();
  if (s.startsWith("<")) {
    const end = s.indexOf(">");
    return { crs: s.slice(1, end), wkt: s.slice(end + 1).trim() };
  }
  return { crs: null, wkt: s };
}

function coords(text) {
  // "x y[, x y ...]" (z/m ignored); bare "(x y)" points of MULTIPOINT also land here.
  return text
    .split(",")
    .map((p) => p.replace(/[()]/g, "").trim().split(/\s+/).map(Number))
    .filter((p) => p.length >= 2 && Number.isFinite(p[0]) && Number.isFinite(p[1]))
    .map((p) => [p[0], p[1]]);
}

// Split "(a), (b), (c)" at depth-0 commas into ["a", "b", "c"].
function groups(body) {
  const out = [];
  let depth = 0;
  let start = -1;
  for (let i = 0; i < body.length; i++) {
    const ch = body[i];
    if (ch === "(") {
      if (depth === 0) start = i + 1;
      depth++;
    } else if (ch === ")") {
      depth--;
      if (depth === 0) out.push(body.slice(start, i));
    }
  }
  return out;
}

/**
 * Parse WKT into {type, parts}: Point -> parts [[x, y]], LineString -> [[[x, y], ...]],
 * Polygon -> [[ring, ...]] (rings of [x, y]); MULTI* and GEOMETRYCOLLECTION flatten into the same
 * three kinds, so callers draw "points", "lines" and "polygons" and never see the nesting.
 */
export function parseWkt(literal) {
  const { wkt } = splitCrs(literal);
  const m = /^\s*([A-Za-z]+)\s*(?:ZM|Z|M)?\s*(.*)$/s.exec(wkt);
  if (!m) throw new Error(`not WKT: ${wkt.slice(0, 40)}`);
  const type = m[1].toUpperCase();
  const rest = m[2].trim();
  const out = { points: [], lines: [], polygons: [] };
  if (/^EMPTY$/i.test(rest)) return out;
  const inner = rest.slice(1, rest.lastIndexOf(")"));
  switch (type) {
    case "POINT":
      out.points.push(...coords(inner));
      break;
    case "MULTIPOINT":
      out.points.push(...coords(inner));
      break;
    case "LINESTRING":
    case "LINEARRING":
      out.lines.push(coords(inner));
      break;
    case "MULTILINESTRING":
      for (const g of groups(inner)) out.lines.push(coords(g));
      break;
    case "POLYGON":
      out.polygons.push(groups(inner).map(coords));
      break;
    case "MULTIPOLYGON":
      for (const poly of groups(inner)) out.polygons.push(groups(poly).map(coords));
      break;
    case "GEOMETRYCOLLECTION":
      for (const part of splitCollection(inner)) {
        const sub = parseWkt(part);
        out.points.push(...sub.points);
        out.lines.push(...sub.lines);
        out.polygons.push(...sub.polygons);
      }
      break;
    default:
      throw new Error(`unsupported WKT type ${type}`);
  }
  return out;
}

function splitCollection(body) {
  const out = [];
  let depth = 0;
  let start = 0;
  for (let i = 0; i < body.length; i++) {
    if (body[i] === "(") depth++;
    else if (body[i] === ")") depth--;
    else if (body[i] === "," && depth === 0) {
      out.push(body.slice(start, i));
      start = i + 1;
    }
  }
  if (body.slice(start).trim()) out.push(body.slice(start));
  return out;
}

/** [minx, miny, maxx, maxy] over every coordinate of parsed geometries, or null. */
export function bounds(geoms) {
  let b = null;
  const add = ([x, y]) => {
    if (!b) b = [x, y, x, y];
    else {
      if (x < b[0]) b[0] = x;
      if (y < b[1]) b[1] = y;
      if (x > b[2]) b[2] = x;
      if (y > b[3]) b[3] = y;
    }
  };
  for (const g of geoms) {
    g.points.forEach(add);
    g.lines.forEach((l) => l.forEach(add));
    g.polygons.forEach((p) => p.forEach((r) => r.forEach(add)));
  }
  return b;
}

/** The point of a parsed geometry closest to (x, y), with its squared distance, or null. */
export function closestPoint(geom, [x, y]) {
  let best = null;
  let bd = Infinity;
  const consider = (p) => {
    const d = (p[0] - x) ** 2 + (p[1] - y) ** 2;
    if (d < bd) {
      bd = d;
      best = p;
    }
  };
  const seg = (a, b) => {
    const dx = b[0] - a[0];
    const dy = b[1] - a[1];
    const L = dx * dx + dy * dy;
    const t = L ? Math.max(0, Math.min(1, ((x - a[0]) * dx + (y - a[1]) * dy) / L)) : 0;
    consider([a[0] + t * dx, a[1] + t * dy]);
  };
  geom.points.forEach(consider);
  for (const l of geom.lines) for (let i = 1; i < l.length; i++) seg(l[i - 1], l[i]);
  for (const p of geom.polygons) for (const r of p) for (let i = 1; i < r.length; i++) seg(r[i - 1], r[i]);
  return best;
}

/** Squared distance from (x, y) to a parsed geometry (Infinity if it is empty). */
export function distance2(geom, xy) {
  const p = closestPoint(geom, xy);
  return p ? (p[0] - xy[0]) ** 2 + (p[1] - xy[1]) ** 2 : Infinity;
}

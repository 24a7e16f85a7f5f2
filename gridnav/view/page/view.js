// gridnav view: the page. Plain JavaScript and SVG, no build step; it asks the server's JSON
// API (gridnav/view/server.py) for what the user clicks and draws the map in world metres
// (SVG y = -world y, so that north is up).
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);
const page = { file: 0, facts: null, map: null, selected: null, target: null, distances: null, box: null };
window.gridnav = page; // for the tests and the curious

async function api(path) {
  const response = await fetch(path);
  const body = response.headers.get("Content-Type") === "application/json" ? await response.json() : null;
  if (!response.ok) throw new Error((body && body.error) || `${path}: HTTP ${response.status}`);
  return body;
}

function showError(error) {
  const box = $("error");
  box.textContent = String(error.message || error);
  box.hidden = false;
}

function element(name, attributes, parent) {
  const node = document.createElementNS(SVG, name);
  for (const [key, value] of Object.entries(attributes)) node.setAttribute(key, value);
  if (parent) parent.appendChild(node);
  return node;
}

function clear(id) { const node = $(id); while (node.firstChild) node.removeChild(node.firstChild); return node; }

function base() { return `/api/files/${page.file}`; }

// -- the map -------------------------------------------------------------------------------
function setBox(box) {
  page.box = box;
  $("map").setAttribute("viewBox", box.join(" "));
}

function fit() {
  const cells = page.map.cells, step = page.map.grid_step_m;
  const xs = cells.map((c) => c[2]), ys = cells.map((c) => -c[3]);
  const x0 = Math.min(...xs) - step, y0 = Math.min(...ys) - step;
  setBox([x0, y0, Math.max(...xs) + step - x0, Math.max(...ys) + step - y0]);
}

function zoom(factor, cx, cy) {
  const [x, y, w, h] = page.box;
  cx = cx === undefined ? x + w / 2 : cx;
  cy = cy === undefined ? y + h / 2 : cy;
  setBox([cx - (cx - x) * factor, cy - (cy - y) * factor, w * factor, h * factor]);
}

function worldPoint(event) {
  const svg = $("map"), point = svg.createSVGPoint();
  point.x = event.clientX;
  point.y = event.clientY;
  return point.matrixTransform(svg.getScreenCTM().inverse());
}

function drawMap() {
  const map = page.map, step = map.grid_step_m;
  const cells = clear("cells"), links = clear("links"), walls = clear("walls"), states = clear("states");
  clear("occupancy");
  clear("path"); clear("policy"); clear("noise"); clear("marks");
  if (map.occupancy) {
    const o = map.occupancy;
    element("image", { href: `${base()}/occupancy.png`, x: o.origin[0], y: o.origin[1], width: o.cols * o.resolution,
      height: o.rows * o.resolution, transform: "scale(1,-1)", preserveAspectRatio: "none", opacity: 0.5 },
    $("occupancy"));
  }
  for (const c of map.cells) {
    element("rect", { class: "cell", x: c[2] - 0.45 * step, y: -c[3] - 0.45 * step, width: 0.9 * step,
      height: 0.9 * step }, cells);
  }
  for (const l of map.links) {
    element("line", { class: "link", x1: l[0], y1: -l[1], x2: l[2], y2: -l[3], "stroke-width": step * 0.06 }, links);
  }
  for (const w of map.walls) {
    element("line", { class: "wall", x1: w[0], y1: -w[1], x2: w[2], y2: -w[3], "stroke-width": step * 0.1 }, walls);
  }
  map.states.forEach(([x, y, r], s) => {
    const a = (r * Math.PI) / 2, dx = Math.cos(a), dy = Math.sin(a);
    const cx = x + 0.25 * step * dx, cy = y + 0.25 * step * dy, size = 0.15 * step;
    const tip = [cx + size * dx, -(cy + size * dy)];
    const left = [cx - size * 0.7 * dx - size * 0.7 * dy, -(cy - size * 0.7 * dy + size * 0.7 * dx)];
    const right = [cx - size * 0.7 * dx + size * 0.7 * dy, -(cy - size * 0.7 * dy - size * 0.7 * dx)];
    const marker = element("polygon", { class: "state" + (map.blocked[s][0] ? " blocked" : ""),
      points: [tip, left, right].map((p) => p.join(",")).join(" "), "data-state": s, "stroke-width": step * 0.015,
      fill: "#8aa" }, states);
    const title = element("title", {}, marker);
    title.textContent = `state ${s}: cell ${map.state_cell[s].join(", ")}, heading ${r}`;
  });
  shade();
}

function shade() {
  const markers = $("states").children, d = page.distances, on = $("shade").checked && d;
  const far = d ? Math.max(1, ...d) : 1;
  for (const marker of markers) {
    const s = Number(marker.dataset.state);
    marker.classList.toggle("selected", s === page.selected);
    marker.classList.toggle("target", s === page.target);
    if (on && d[s] >= 0) {
      const t = d[s] / far;
      marker.setAttribute("fill", `hsl(${200 - 160 * t}, 70%, ${70 - 25 * t}%)`);
    } else {
      marker.setAttribute("fill", on ? "#ccc" : "#8aa");
    }
  }
}

// -- a state's panel -------------------------------------------------------------------------
function image(src, caption, under) {
  // under: an image drawn beneath (the RGB view, when a layer is overlaid on it)
  const figure = document.createElement("figure");
  const stack = document.createElement("div");
  stack.className = "stack";
  for (const [url, name] of (under ? [[under, "under"], [src, "over"]] : [[src, ""]])) {
    const img = document.createElement("img");
    img.src = url;
    img.alt = caption;
    if (name) img.className = name;
    stack.appendChild(img);
  }
  const text = document.createElement("figcaption");
  text.textContent = caption;
  figure.append(stack, text);
  return figure;
}

function viewUrl(s, k, layer) {
  return `${base()}/states/${s}/views/${k}.png?layer=${layer || $("layer").value}`;
}

function view(s, k, caption) {
  const overlaid = $("overlay").checked && $("layer").value !== "rgb";
  return image(viewUrl(s, k), caption, overlaid ? viewUrl(s, k, "rgb") : null);
}

async function select(s) {
  page.selected = s;
  const state = await api(`${base()}/states/${s}`);
  page.state = state;
  $("state-id").textContent = s;
  const heading = ["+x", "+y", "−x", "−y"][state.rotation];
  $("state-facts").textContent = `cell (${state.cell.join(", ")}), heading ${state.rotation} (${heading}), ` +
    `pose x ${state.pose[0].toFixed(2)} m, y ${state.pose[1].toFixed(2)} m; ` +
    `${state.valid.filter(Boolean).length} of ${state.valid.length} views`;
  $("set-target").disabled = false;
  drawViews();
  drawNoise(state);
  shade();
  if (page.target !== null) await drawPath();
}

function drawViews() {
  const state = page.state;
  if (!state) return;
  const views = clear("views"), headings = clear("headings");
  state.valid.forEach((ok, k) => { if (ok) views.appendChild(view(state.state, k, `view ${k}`)); });
  state.headings.forEach((s, r) => {
    if (s !== null) headings.appendChild(view(s, 0, `heading ${r}: state ${s}`));
  });
  if (page.target !== null) {
    clear("target-view").appendChild(image(viewUrl(page.target, 0), `target ${page.target}, view 0`));
  }
}

function drawNoise(state) {
  const group = clear("noise"), step = page.map.grid_step_m;
  for (const pose of state.view_poses) {
    if (!pose) continue;
    element("circle", { class: "noise", cx: pose[0], cy: -pose[1], r: step * 0.035 }, group);
    element("line", { x1: pose[0], y1: -pose[1], x2: pose[0] + 0.1 * step * Math.cos(pose[2]),
      y2: -(pose[1] + 0.1 * step * Math.sin(pose[2])), stroke: "#c62828", "stroke-width": step * 0.015 }, group);
  }
}

// -- target, path, policy --------------------------------------------------------------------
async function setTarget(s) {
  page.target = s;
  $("target-id").textContent = s;
  $("show-policy").disabled = false;
  clear("target-view").appendChild(image(viewUrl(s, 0), `target ${s}, view 0`));
  await drawPath();
}

async function drawPath() {
  const start = page.selected === null ? page.target : page.selected;
  const result = await api(`${base()}/path?start=${start}&target=${page.target}`);
  page.path = result;
  page.distances = result.distances;
  $("path-length").textContent = result.distance;
  $("file-distance").textContent = result.file_distance;
  $("path-facts").textContent = result.distance < 0 ? `state ${start} cannot reach the target` :
    `from state ${start}: ${result.distance} actions`;
  $("path-actions").textContent = result.actions.join(" · ");
  const group = clear("path"), step = page.map.grid_step_m;
  if (result.states.length > 1) {
    const points = result.states.map((s) => [page.map.states[s][0], -page.map.states[s][1]].join(","));
    element("polyline", { class: "path", id: "path-line", points: points.join(" "), "stroke-width": step * 0.08,
      "data-states": result.states.join(",") }, group);
  }
  shade();
}

async function showPolicy() {
  const query = page.selected === null ? "" : `&start=${page.selected}`;
  const result = await api(`${base()}/policy?target=${page.target}${query}`);
  const group = clear("policy"), step = page.map.grid_step_m;
  for (const [x, y, dx, dy] of result.arrows) {
    if (Math.hypot(dx, dy) < 0.05 * step) continue;
    element("line", { class: "arrow", x1: x, y1: -y, x2: x + 0.9 * dx, y2: -(y + 0.9 * dy),
      "stroke-width": step * 0.03, "marker-end": "url(#arrowhead)" }, group);
  }
  if (result.episode.length > 1) {
    const points = result.episode.map((s) => [page.map.states[s][0], -page.map.states[s][1]].join(","));
    element("polyline", { class: "episode " + (result.reached ? "reached" : "missed"), points: points.join(" "),
      "stroke-width": step * 0.05 }, group);
  }
  $("policy-facts").textContent = `run ${result.run}: arrows, the expected move at each cell; ` +
    (result.episode.length ? `its greedy episode from ${page.selected}: ${result.episode.length - 1} actions, ` +
      (result.reached ? "reached" : "not reached") : "select a state for its episode");
}

// -- the card ---------------------------------------------------------------------------------
async function drawCard() {
  const card = await api(`${base()}/card`);
  const list = clear("card");
  const fields = [["title", card.card.title], ["licence", card.card.license], ["authors", (card.card.authors || []).join("; ")],
    ["url", card.card.url], ["description", card.card.description], ["citation", card.card.citation],
    ["schema", `gridnav.grid ${card.schema_version}, written by gridnav ${card.created_with}`]];
  for (const [name, value] of fields) {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = name;
    dd.textContent = value || "–";
    list.append(dt, dd);
  }
  const c = card.checksums;
  $("checksums").textContent = `checksums: recorded for ${c.recorded} of ${c.datasets} datasets` +
    (c.missing.length ? ` (none for ${c.missing.join(", ")})` : "") + "; validate checks them";
  if (card.card_problems.length) $("checksums").textContent += ` — card: ${card.card_problems.join("; ")}`;
  $("provenance").textContent = JSON.stringify(card.provenance, null, 1);
  showVerdict(card.validation);
}

function showVerdict(result) {
  const verdict = $("verdict");
  if (!result) {
    verdict.textContent = page.facts.remote ? "(reads the whole file)" : "";
    return;
  }
  verdict.textContent = result.valid ? "valid" + (result.unverified.length ? ` (no checksum: ${result.unverified.join(", ")})` : "")
    : `${result.problems.length} problem(s): ${result.problems.join("; ")}`;
  verdict.className = result.valid ? "valid" : "invalid";
}

async function showTransfer() {
  const files = (await api("/api/files")).files, f = files[page.file];
  $("transfer").textContent = f.remote ? `read ${(f.transferred_bytes / 1024).toFixed(0)} KiB of ` +
    `${(f.size_bytes / 2 ** 20).toFixed(1)} MiB (${(100 * f.transferred_bytes / f.size_bytes).toFixed(1)}%)` : "";
}

// -- start -------------------------------------------------------------------------------------
async function open(index) {
  page.file = index;
  page.selected = page.target = page.distances = page.state = null;
  for (const id of ["views", "headings", "target-view"]) clear(id);
  $("state-id").textContent = $("target-id").textContent = "–";
  $("set-target").disabled = $("show-policy").disabled = true;
  page.facts = page.files[index];
  const f = page.facts;
  $("facts").textContent = `${f.name}: ${f.states} states (${f.cells} cells), ${f.views} views of ` +
    `${f.image_size[1]}×${f.image_size[0]}, step ${f.grid_step_m} m, noise ${f.noise.model}` +
    (f.noise.model === "none" ? "" : ` ρ ${f.noise.ratio}`);
  const layer = clear("layer");
  for (const name of f.layers) layer.appendChild(new Option(name, name));
  page.map = await api(`${base()}/map`);
  drawMap();
  fit();
  window.gridnavFirstPaint = performance.now();
  await Promise.all([drawCard(), showTransfer()]);
}

async function start() {
  const answer = await api("/api/files");
  page.files = answer.files;
  $("show-policy").hidden = !answer.policy;
  const choice = $("file");
  answer.files.forEach((f, i) => choice.appendChild(new Option(`${f.name} (${f.source})`, i)));
  choice.hidden = answer.files.length < 2;
  const defs = element("defs", {}, $("map"));
  const head = element("marker", { id: "arrowhead", viewBox: "0 0 10 10", refX: 8, refY: 5, markerWidth: 4,
    markerHeight: 4, orient: "auto-start-reverse" }, defs);
  element("path", { d: "M 0 0 L 10 5 L 0 10 z", fill: "#666" }, head);
  await open(0);
}

function wire() {
  const svg = $("map");
  let drag = null;
  svg.addEventListener("pointerdown", (event) => {
    if (event.target.classList.contains("state")) return;
    drag = { x: event.clientX, y: event.clientY, box: page.box.slice() };
    svg.classList.add("dragging");
  });
  window.addEventListener("pointermove", (event) => {
    if (!drag) return;
    const scale = page.box[2] / svg.clientWidth;
    setBox([drag.box[0] - (event.clientX - drag.x) * scale, drag.box[1] - (event.clientY - drag.y) * scale,
      drag.box[2], drag.box[3]]);
  });
  window.addEventListener("pointerup", () => { drag = null; svg.classList.remove("dragging"); });
  svg.addEventListener("wheel", (event) => {
    event.preventDefault();
    const p = worldPoint(event);
    zoom(event.deltaY > 0 ? 1.15 : 1 / 1.15, p.x, p.y);
  }, { passive: false });
  svg.addEventListener("click", (event) => {
    const s = event.target.dataset && event.target.dataset.state;
    if (s !== undefined) select(Number(s)).catch(showError);
  });
  $("zoom-in").onclick = () => zoom(1 / 1.5);
  $("zoom-out").onclick = () => zoom(1.5);
  $("fit").onclick = fit;
  $("shade").onchange = shade;
  $("layer").onchange = drawViews;
  $("overlay").onchange = drawViews;
  $("set-target").onclick = () => setTarget(page.selected).catch(showError);
  $("show-policy").onclick = () => showPolicy().catch(showError);
  $("validate").onclick = async () => {
    $("verdict").textContent = "validating…";
    try { showVerdict(await api(`${base()}/validate`)); await showTransfer(); } catch (error) { showError(error); }
  };
  $("file").onchange = (event) => open(Number(event.target.value)).catch(showError);
}

wire();
start().catch(showError);

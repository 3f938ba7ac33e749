// sagjax app: pick a photo, click the two attachment points of each
// conductor, measure, save.
//
// Conductors: one, unnamed, is the README's plain record (top-level ends_px
// and ranges_m); several (or one with a name) are saved in its
// multi-conductor format ("conductors": [{name, ends_px, ranges_m}, ...]),
// and the API answers those with a list, one result per conductor.
//
// Pixel convention (OpenCV, as the records): x = column, y = row, (0, 0) is
// the centre of the top-left pixel, so a W-wide photo spans x in [-0.5, W-0.5].
// The view maps a photo point to canvas CSS pixels by
//     canvas = offset + (photo + 0.5) * scale
// (`photoToCanvas`); `window.sagjax.imageToClient` adds the canvas's place on
// the page, for tests that click a given photo pixel.
"use strict";

const TOKEN = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);

const S = {
  files: null,
  photo: null, // FOLDER-relative path
  W: 0, H: 0, // full-resolution size, displayed grid
  preview: null, pscale: 1, // preview bitmap and its px per photo px
  crop: null, // {bitmap, x0, y0, w, h}: full-resolution pixels of the visible part
  view: { s: 1, ox: 0, oy: 0 },
  // Each conductor: its name, both clicked ends, both ranges (as typed) and the
  // opened record's other fields of its entry (kept, e.g. its own click_sigma_px).
  conductors: [newConductor("")],
  active: 0, // the conductor that clicks and the end / range inputs edit
  base: {}, // the opened record's fields (unknown ones too: their warnings must show)
  recordPath: null,
  result: null, resultStale: false,
  drag: null,
  measuring: false,
};

function newConductor(name) { return { name, ends: [null, null], r: ["", ""], extra: {} }; }

// The active conductor's ends (tests and the single-conductor code read S.ends).
Object.defineProperty(S, "ends", {
  get() { return S.conductors[S.active].ends; },
  set(v) { S.conductors[S.active].ends = v; },
});

// Several conductors, or one with a name: the multi-conductor record format.
const isMulti = () => S.conductors.length > 1 || S.conductors[0].name !== "";
// Colours as in the saved overlay (sagjax.plot.overlay_photo); one conductor
// keeps the yellow markers.
const COLOURS = ["#ff3b30", "#0a84ff", "#30d158", "#ff9f0a", "#bf5af2", "#64d2ff"];
const markerColour = (i) => (isMulti() ? COLOURS[i % COLOURS.length] : "#ffd60a");
const conductorLabel = (c, i) => c.name || `conductor ${i + 1}`;
// The answer as a list: one result per conductor (a plain record's one result).
const resultList = () => (Array.isArray(S.result) ? S.result : S.result ? [S.result] : []);
const activeResult = () => resultList()[Array.isArray(S.result) ? S.active : 0] || null;

// ------------------------------------------------------------------ API

async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  if (TOKEN) headers["X-Sagjax-Token"] = TOKEN;
  const r = await fetch(path, Object.assign({}, opts, { headers }));
  return r;
}

async function apiJSON(path, opts = {}) {
  const r = await api(path, opts);
  let body;
  try { body = await r.json(); } catch (e) { body = { error: `${r.status} ${r.statusText}` }; }
  if (!r.ok) {
    const err = new Error(body.error || `${r.status} ${r.statusText}`);
    err.status = r.status; err.body = body;
    throw err;
  }
  return body;
}

const postJSON = (path, obj) => apiJSON(path, {
  method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(obj),
});

async function bitmapOf(path) {
  const r = await api(path);
  if (!r.ok) {
    let msg = `${r.status}`;
    try { msg = (await r.json()).error || msg; } catch (e) { /* not JSON */ }
    throw new Error(msg);
  }
  return { bitmap: await createImageBitmap(await r.blob()), headers: r.headers };
}

function showError(msg) { $("error").textContent = msg || ""; }

// ------------------------------------------------------------------ coordinates

function photoToCanvas(x, y, v = S.view) { return [v.ox + (x + 0.5) * v.s, v.oy + (y + 0.5) * v.s]; }
function canvasToPhoto(cx, cy, v = S.view) { return [(cx - v.ox) / v.s - 0.5, (cy - v.oy) / v.s - 0.5]; }

function imageToClient(x, y) {
  const r = $("view").getBoundingClientRect();
  const [cx, cy] = photoToCanvas(x, y);
  return { x: r.left + cx, y: r.top + cy };
}

function clientToImage(clientX, clientY) {
  const r = $("view").getBoundingClientRect();
  const [x, y] = canvasToPhoto(clientX - r.left, clientY - r.top);
  return { x, y };
}

// ------------------------------------------------------------------ drawing

function canvasSize(c) {
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const ctx = c.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, w, h];
}

// Colours by what the wire does under each of the 16 segments of the curve
// (diagnostics.segments: 1 on the wire, -1 beside it, 0 no wire): a refusal
// shows where the curve and the wire disagree.
const SEG_COLOUR = { "1": "#30d158", "-1": "#ff9f0a", "0": "#ff2d55" };

function drawScene(ctx, v, w, h, crop) {
  ctx.fillStyle = "#2c2c2e";
  ctx.fillRect(0, 0, w, h);
  if (!S.preview) return;
  ctx.imageSmoothingEnabled = v.s < 2;
  ctx.drawImage(S.preview, v.ox, v.oy, S.W * v.s, S.H * v.s);
  if (crop) {
    // crop pixels [x0, x0+w) span photo coordinates [x0 - 0.5, x0 + w - 0.5]
    const [cx, cy] = photoToCanvas(crop.x0 - 0.5, crop.y0 - 0.5, v);
    ctx.drawImage(crop.bitmap, cx, cy, crop.w * v.s, crop.h * v.s);
  }
  drawResult(ctx, v);
  drawEnds(ctx, v);
}

// Rails: at this zoom (canvas px per photo px) and beyond, 2.5 line-spread
// stds (at least 2 photo px) either side of the curve, as in the saved overlay.
const RAIL_MIN_ZOOM = 4, RAIL_WIDTHS = 2.5, RAIL_MIN_PX = 2;

function railGapPx(d) {
  const lsf = d.diagnostics && d.diagnostics.lsf_std_px;
  return Number.isFinite(lsf) ? Math.max(RAIL_MIN_PX, RAIL_WIDTHS * lsf) : RAIL_MIN_PX;
}

// The polyline moved by +-gap photo px along its normals (central differences).
function rails(curve, gap) {
  const n = curve.length;
  const normal = curve.map((_, i) => {
    const [xa, ya] = curve[Math.max(0, i - 1)], [xb, yb] = curve[Math.min(n - 1, i + 1)];
    const len = Math.hypot(xb - xa, yb - ya) || 1;
    return [-(yb - ya) / len, (xb - xa) / len];
  });
  return [-1, 1].map((side) => curve.map(([x, y], i) => [x + side * gap * normal[i][0], y + side * gap * normal[i][1]]));
}

// What to stroke for result d in view v: the curve, or zoomed in its two rails.
function curveLines(d, v) {
  return v.s >= RAIL_MIN_ZOOM ? rails(d.curve_px, railGapPx(d)) : [d.curve_px];
}

function drawResult(ctx, v) {
  if (Array.isArray(S.result)) { S.result.forEach((d, i) => drawConductorResult(ctx, v, d, i)); return; }
  const d = S.result;
  if (!d || !d.curve_px || d.curve_px.length < 2) return;
  ctx.save();
  ctx.globalAlpha = S.resultStale ? 0.35 : 1;
  const segs = (d.diagnostics && d.diagnostics.segments) || [];
  ctx.lineWidth = 1.6;
  // Zoomed in, a line drawn on the wire hides it: the curve is then drawn
  // as two rails either side (sagjax.plot.inset_rails_px), the wire between.
  for (const line of curveLines(d, v)) {
    const pts = line.map(([x, y]) => photoToCanvas(x, y, v));
    if (d.status === "ok" || !segs.length) {
      ctx.strokeStyle = "#ff3b30";
      polyline(ctx, pts);
      continue;
    }
    const n = segs.length;
    for (let k = 0; k < n; k++) {
      const i0 = Math.floor((k * (pts.length - 1)) / n), i1 = Math.ceil(((k + 1) * (pts.length - 1)) / n);
      ctx.strokeStyle = SEG_COLOUR[String(segs[k])] || "#ff3b30";
      ctx.setLineDash(segs[k] === 0 ? [6, 4] : []);
      polyline(ctx, pts.slice(i0, i1 + 1));
    }
    ctx.setLineDash([]);
  }
  const used = d.ends_px;
  if (used && used.every((p) => p.every(Number.isFinite))) {
    const a = photoToCanvas(...used[0], v), b = photoToCanvas(...used[1], v);
    ctx.strokeStyle = "#0a84ff"; ctx.lineWidth = 1; ctx.setLineDash([5, 4]);
    polyline(ctx, [a, b]);
    ctx.setLineDash([]);
    ctx.strokeStyle = "#30d158"; ctx.lineWidth = 1.5;
    for (const p of [a, b]) { ctx.beginPath(); ctx.arc(p[0], p[1], 9, 0, 2 * Math.PI); ctx.stroke(); }
  }
  ctx.restore();
}

// One conductor's fitted curve in its colour: solid when ok, dashed when
// refused; its name at mid-span (several conductors on one photo).
function drawConductorResult(ctx, v, d, i) {
  if (!d || !d.curve_px || d.curve_px.length < 2) return;
  ctx.save();
  ctx.globalAlpha = S.resultStale ? 0.35 : 1;
  const pts = d.curve_px.map(([x, y]) => photoToCanvas(x, y, v));
  ctx.strokeStyle = COLOURS[i % COLOURS.length];
  ctx.lineWidth = i === S.active ? 2.2 : 1.6;
  ctx.setLineDash(d.status === "ok" ? [] : [6, 4]);
  // Zoomed in, rails either side of the wire, as for a single conductor.
  for (const line of curveLines(d, v)) polyline(ctx, line.map(([x, y]) => photoToCanvas(x, y, v)));
  ctx.setLineDash([]);
  const [mx, my] = pts[Math.floor(pts.length / 2)];
  ctx.fillStyle = ctx.strokeStyle; ctx.font = "bold 12px system-ui";
  ctx.fillText(`${d.conductor || i + 1}: ${d.status === "ok" ? d.sag_m.toFixed(3) + " m" : d.status}`, mx + 6, my - 6);
  ctx.restore();
}

function polyline(ctx, pts) {
  ctx.beginPath();
  pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
  ctx.stroke();
}

// Every conductor's clicked ends, each conductor in its own colour, labelled
// with its name and the end's number (the selected conductor drawn bolder).
function drawEnds(ctx, v) {
  S.conductors.forEach((c, k) => c.ends.forEach((e, i) => {
    if (!e) return;
    const [x, y] = photoToCanvas(e[0], e[1], v);
    const colour = markerColour(k);
    ctx.strokeStyle = colour; ctx.lineWidth = k === S.active ? 2.2 : 1.3;
    ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(x - 12, y); ctx.lineTo(x - 3, y); ctx.moveTo(x + 3, y); ctx.lineTo(x + 12, y);
    ctx.moveTo(x, y - 12); ctx.lineTo(x, y - 3); ctx.moveTo(x, y + 3); ctx.lineTo(x, y + 12); ctx.stroke();
    ctx.fillStyle = colour; ctx.font = "bold 12px system-ui";
    ctx.fillText(isMulti() ? `${c.name || k + 1} ${i + 1}` : String(i + 1), x + 9, y - 9);
  }));
}

function redraw() {
  const c = $("view");
  const [ctx, w, h] = canvasSize(c);
  drawScene(ctx, S.view, w, h, S.crop);
  c.dataset.scale = S.view.s; c.dataset.offsetX = S.view.ox; c.dataset.offsetY = S.view.oy;
  scheduleCrop();
}

// Full-resolution pixels once the view shows more detail than the preview.
let cropTimer = null, cropSeq = 0;
function scheduleCrop() {
  clearTimeout(cropTimer);
  cropTimer = setTimeout(fetchCrop, 120);
}

async function fetchCrop() {
  if (!S.photo || S.view.s <= S.pscale * 1.05) { S.crop = null; return; }
  const c = $("view");
  const [ax, ay] = canvasToPhoto(0, 0), [bx, by] = canvasToPhoto(c.clientWidth, c.clientHeight);
  const x0 = Math.max(0, Math.floor(ax)), y0 = Math.max(0, Math.floor(ay));
  const x1 = Math.min(S.W, Math.ceil(bx) + 1), y1 = Math.min(S.H, Math.ceil(by) + 1);
  if (x1 <= x0 || y1 <= y0) return;
  if (S.crop && S.crop.photo === S.photo && S.crop.x0 <= x0 && S.crop.y0 <= y0 &&
      S.crop.x0 + S.crop.w >= x1 && S.crop.y0 + S.crop.h >= y1 && S.crop.res >= Math.min(1, S.view.s)) return;
  const seq = ++cropSeq, photo = S.photo;
  const maxPx = Math.ceil(Math.max(c.clientWidth, c.clientHeight) * (window.devicePixelRatio || 1));
  try {
    const q = `path=${encodeURIComponent(photo)}&x=${x0}&y=${y0}&w=${x1 - x0}&h=${y1 - y0}&max_px=${maxPx}`;
    const { bitmap } = await bitmapOf(`/api/crop?${q}`);
    if (seq !== cropSeq || photo !== S.photo) return;
    S.crop = { bitmap, photo, x0, y0, w: x1 - x0, h: y1 - y0, res: bitmap.width / (x1 - x0) };
    c.dataset.cropRes = S.crop.res;
    const [ctx, w, h] = canvasSize(c);
    drawScene(ctx, S.view, w, h, S.crop);
  } catch (e) { /* the preview stays */ }
}

function fitView() {
  const c = $("view");
  const s = Math.min(c.clientWidth / S.W, c.clientHeight / S.H) || 1;
  S.view = { s, ox: (c.clientWidth - S.W * s) / 2, oy: (c.clientHeight - S.H * s) / 2 };
  redraw();
}

function zoomAt(cx, cy, factor) {
  const v = S.view;
  const s = Math.min(64, Math.max(0.01, v.s * factor));
  const [x, y] = canvasToPhoto(cx, cy);
  S.view = { s, ox: cx - (x + 0.5) * s, oy: cy - (y + 0.5) * s };
  redraw();
}

// The loupe: 4x the view's magnification at the cursor (at least 2 screen px per photo px).
function drawLoupe(cx, cy) {
  const L = $("loupe");
  if (!S.preview || cx === null) { L.style.display = "none"; return; }
  const [x, y] = canvasToPhoto(cx, cy);
  const s = Math.max(2, S.view.s * 4), R = L.width / 2;
  const v = { s, ox: R - (x + 0.5) * s, oy: R - (y + 0.5) * s };
  const ctx = L.getContext("2d");
  drawScene(ctx, v, L.width, L.height, S.crop);
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.moveTo(R - 20, R); ctx.lineTo(R + 20, R); ctx.moveTo(R, R - 20); ctx.lineTo(R, R + 20); ctx.stroke();
  const c = $("view");
  L.style.left = `${cx + 24 + L.width > c.clientWidth ? cx - 24 - L.width : cx + 24}px`;
  L.style.top = `${Math.max(0, Math.min(c.clientHeight - L.height, cy - L.height / 2))}px`;
  L.style.display = "block";
}

// ------------------------------------------------------------------ interaction

function canvasPoint(ev) {
  const r = $("view").getBoundingClientRect();
  return [ev.clientX - r.left, ev.clientY - r.top];
}

// The marker nearest the canvas point, of any conductor: {k, i} or null.
function nearestEnd(cx, cy, maxPx) {
  let best = null, bestD = maxPx;
  S.conductors.forEach((c, k) => c.ends.forEach((e, i) => {
    if (!e) return;
    const [x, y] = photoToCanvas(e[0], e[1]);
    const d = Math.hypot(x - cx, y - cy);
    // ties go to the selected conductor (two conductors may share a pole top)
    if (d < bestD || (d === bestD && k === S.active)) { best = { k, i }; bestD = d; }
  }));
  return best;
}

function setEnd(i, xy) {
  S.ends[i] = [Math.min(S.W - 0.5, Math.max(-0.5, xy[0])), Math.min(S.H - 0.5, Math.max(-0.5, xy[1]))];
  endsToInputs();
  renderConductors();
  markStale();
}

function endsToInputs() {
  S.ends.forEach((e, i) => {
    $(`x${i + 1}`).value = e ? e[0].toFixed(2) : "";
    $(`y${i + 1}`).value = e ? e[1].toFixed(2) : "";
  });
}

function inputsToEnds() {
  [0, 1].forEach((i) => {
    const x = parseFloat($(`x${i + 1}`).value), y = parseFloat($(`y${i + 1}`).value);
    S.ends[i] = Number.isFinite(x) && Number.isFinite(y) ? [x, y] : null;
  });
  renderConductors();
  markStale();
  redraw();
}

function inputsToRanges() {
  S.conductors[S.active].r = [$("r1").value, $("r2").value];
  markStale();
}

// ------------------------------------------------------------------ conductors

// The conductor list: colour, name (editable), whether both ends are
// clicked, and a remove button; a click selects the conductor to edit.
function renderConductors() {
  const rows = S.conductors.map((c, k) => {
    const row = document.createElement("div");
    row.className = "cond" + (k === S.active ? " active" : "");
    row.dataset.index = String(k);
    const sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = markerColour(k);
    const name = document.createElement("input");
    name.className = "name"; name.value = c.name;
    name.placeholder = S.conductors.length > 1 ? `conductor ${k + 1}` : "name (optional)";
    name.oninput = () => {
      c.name = name.value.trim();
      // naming the only conductor switches to the multi-conductor colours
      $("conductors").querySelectorAll(".swatch").forEach((el, j) => { el.style.background = markerColour(j); });
      $("active-name").textContent = activeNameText();
      markStale(); redraw();
    };
    const n = c.ends.filter(Boolean).length;
    const state = document.createElement("span");
    state.className = "small"; state.textContent = n === 2 ? "2 ends" : `click end ${c.ends[0] ? 2 : 1}`;
    const rm = document.createElement("button");
    rm.className = "remove"; rm.textContent = "×"; rm.title = `remove ${conductorLabel(c, k)}`;
    rm.onclick = (ev) => { ev.stopPropagation(); removeConductor(k); };
    row.append(sw, name, state, rm);
    row.onclick = (ev) => { if (ev.target !== name) selectConductor(k); };
    name.onfocus = () => selectConductor(k, false);
    return row;
  });
  $("conductors").replaceChildren(...rows);
  $("active-name").textContent = activeNameText();
}

function activeNameText() {
  return isMulti() ? `of ${conductorLabel(S.conductors[S.active], S.active)}` : "";
}

// Show conductor k's ends and ranges in the inputs (and its result's insets).
function selectConductor(k, rerender = true) {
  if (k === S.active && !rerender) return;
  S.active = k;
  endsToInputs();
  const c = S.conductors[k];
  $("r1").value = c.r[0]; $("r2").value = c.r[1];
  if (rerender) renderConductors();
  else for (const row of $("conductors").children) row.classList.toggle("active", row.dataset.index === String(k));
  $("active-name").textContent = activeNameText();
  highlightResult();
  redraw();
}

function addConductor() {
  // A first conductor without a name is named A, the next ones B, C, ...
  const used = new Set(S.conductors.map((c) => c.name));
  if (S.conductors.length === 1 && !S.conductors[0].name) { S.conductors[0].name = "A"; used.add("A"); }
  let name = "";
  for (let i = 0; i < 26 && !name; i++) { const n = String.fromCharCode(65 + i); if (!used.has(n)) name = n; }
  S.conductors.push(newConductor(name));
  clearResult();
  selectConductor(S.conductors.length - 1);
}

function removeConductor(k) {
  S.conductors.splice(k, 1);
  if (!S.conductors.length) S.conductors.push(newConductor(""));
  clearResult();
  selectConductor(Math.min(S.active > k ? S.active - 1 : S.active, S.conductors.length - 1));
}

function resetConductors(list) {
  S.conductors = list && list.length ? list : [newConductor("")];
  S.active = 0;
  selectConductor(0);
}

function markStale() {
  if (S.result && !S.resultStale) {
    S.resultStale = true;
    $("result").classList.add("stale");
  }
}

function setupViewer() {
  const c = $("view");
  c.addEventListener("pointerdown", (ev) => {
    if (!S.preview) return;
    c.setPointerCapture(ev.pointerId);
    if (ev.button === 2) return; // right button: the context menu removes a marker
    const [cx, cy] = canvasPoint(ev);
    const hit = nearestEnd(cx, cy, 10);
    if (hit && hit.k !== S.active) selectConductor(hit.k); // dragging a marker selects its conductor
    S.drag = hit ? { kind: "end", i: hit.i } : { kind: "pan", x: cx, y: cy, v: Object.assign({}, S.view), moved: false };
  });
  c.addEventListener("contextmenu", (ev) => {
    // Right-click on a marker removes that end (click again to place it anew).
    const [cx, cy] = canvasPoint(ev);
    const hit = S.preview && nearestEnd(cx, cy, 10);
    if (!hit) return;
    ev.preventDefault();
    selectConductor(hit.k);
    S.ends[hit.i] = null;
    endsToInputs(); renderConductors(); markStale(); redraw();
  });
  c.addEventListener("pointermove", (ev) => {
    const [cx, cy] = canvasPoint(ev);
    if (S.preview) {
      const [x, y] = canvasToPhoto(cx, cy);
      $("cursor").textContent = `x ${x.toFixed(2)}  y ${y.toFixed(2)}`;
    }
    const d = S.drag;
    if (d && d.kind === "end") { setEnd(d.i, canvasToPhoto(cx, cy)); redraw(); }
    else if (d && d.kind === "pan") {
      if (Math.hypot(cx - d.x, cy - d.y) > 3) d.moved = true;
      if (d.moved) { S.view = { s: d.v.s, ox: d.v.ox + cx - d.x, oy: d.v.oy + cy - d.y }; redraw(); }
    }
    drawLoupe(d && d.kind === "pan" && d.moved ? null : cx, cy);
  });
  c.addEventListener("pointerup", (ev) => {
    const d = S.drag; S.drag = null;
    if (!d || !S.preview) return;
    const [cx, cy] = canvasPoint(ev);
    if (d.kind === "pan" && !d.moved) {
      // A click: the first missing end, else the nearer one moves here.
      const xy = canvasToPhoto(cx, cy);
      let i = S.ends[0] ? (S.ends[1] ? -1 : 1) : 0;
      if (i < 0) {
        const dist = S.ends.map((e) => Math.hypot(e[0] - xy[0], e[1] - xy[1]));
        i = dist[0] <= dist[1] ? 0 : 1;
      }
      setEnd(i, xy);
      redraw();
    }
  });
  c.addEventListener("pointerleave", () => drawLoupe(null, null));
  c.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const [cx, cy] = canvasPoint(ev);
    zoomAt(cx, cy, Math.pow(1.2, -ev.deltaY / 100));
  }, { passive: false });
  window.addEventListener("resize", () => { if (S.preview) redraw(); });
  $("fit").onclick = () => S.preview && fitView();
  $("zoom1").onclick = () => {
    if (!S.preview) return;
    zoomAt(c.clientWidth / 2, c.clientHeight / 2, 1 / S.view.s);
  };
  for (const id of ["x1", "y1", "x2", "y2"]) $(id).addEventListener("change", inputsToEnds);
  for (const id of ["r1", "r2"]) $(id).addEventListener("input", inputsToRanges);
  for (const id of ["range-sigma", "click-sigma", "roll", "pitch", "level-sigma", "camera", "uncertainty", "camera-height", "conductor-type"]) {
    $(id).addEventListener("change", markStale);
  }
}

// ------------------------------------------------------------------ folder view

async function refreshFiles() {
  const f = await apiJSON("/api/files");
  S.files = f;
  $("folder").textContent = f.folder;
  const photos = $("photos");
  photos.replaceChildren(...f.photos.map((p) => {
    const li = document.createElement("li");
    li.textContent = p.path + (p.size ? `  (${p.size[0]}×${p.size[1]})` : "");
    li.dataset.path = p.path;
    li.className = p.path === S.photo ? "current" : "";
    li.onclick = () => openPhoto(p.path, true).catch((e) => showError(e.message));
    return li;
  }));
  const recs = $("records");
  recs.replaceChildren(...f.records.map((r) => {
    const li = document.createElement("li");
    li.dataset.path = r.path;
    li.append(document.createTextNode(r.path + " "));
    // A multi-conductor record: one badge per conductor, named.
    const items = r.conductors || [r];
    for (const c of items) {
      const badge = document.createElement("span");
      badge.className = `badge ${statusClass(c.status)}`;
      if (c.conductor != null) badge.dataset.conductor = c.conductor;
      badge.textContent = (c.conductor != null ? `${c.conductor} ` : "") + c.status +
        (c.status === "ok" && c.sag_m != null ? ` ${c.sag_m.toFixed(3)} m` : "");
      badge.title = c.message || "";
      li.append(badge);
    }
    li.title = r.conductors ? "" : r.message || "";
    li.className = r.path === S.recordPath ? "current" : "";
    li.onclick = () => openRecord(r.path).catch((e) => showError(e.message));
    return li;
  }));
  const sel = $("camera"), keep = sel.value;
  const opts = f.cameras.map((p) => new Option(p, p));
  if (S.base && typeof S.base.camera === "object" && S.base.camera) opts.unshift(new Option("(the record's own camera)", "__inline__"));
  if (!opts.length) opts.push(new Option("(no camera file in the folder: calibrate one)", ""));
  sel.replaceChildren(...opts);
  if ([...sel.options].some((o) => o.value === keep)) sel.value = keep;
  $("calib-photos").replaceChildren(...f.photos.map((p) => {
    const l = document.createElement("label");
    l.style.display = "block";
    const cb = document.createElement("input");
    cb.type = "checkbox"; cb.value = p.path;
    l.append(cb, document.createTextNode(" " + p.path));
    return l;
  }));
}

function statusClass(s) {
  return s === "ok" ? "ok" : s === "error" ? "error" : s === "not measured" ? "" : "refused";
}

async function openPhoto(path, fresh) {
  showError("");
  if (fresh) {
    S.base = {}; S.recordPath = null; resetConductors(); clearResult();
    $("camera-height").value = ""; $("conductor-type").value = "";
    $("record-path").value = ""; $("saved").textContent = "";
  }
  const { bitmap, headers } = await bitmapOf(`/api/photo?path=${encodeURIComponent(path)}`);
  S.photo = path;
  S.W = parseInt(headers.get("X-Image-Width"), 10);
  S.H = parseInt(headers.get("X-Image-Height"), 10);
  S.preview = bitmap; S.pscale = bitmap.width / S.W; S.crop = null;
  for (const li of $("photos").children) li.classList.toggle("current", li.dataset.path === path);
  fitView();
}

async function openRecord(path) {
  showError("");
  delete document.body.dataset.record;
  const r = await apiJSON(`/api/record?path=${encodeURIComponent(path)}`);
  const rec = r.record;
  if (typeof rec.image !== "string") throw new Error(`record ${path} names no photo ('image')`);
  await openPhoto(rec.image, false);
  S.base = Object.assign({}, rec); S.recordPath = r.path;
  delete S.base.conductors; // the page's conductors replace them (recordFromPage)
  $("record-path").value = r.path;
  const entries = Array.isArray(rec.conductors) ? rec.conductors : [rec];
  resetConductors(entries.map((e, k) => conductorFromEntry(e, Array.isArray(rec.conductors) ? k : null)));
  $("camera-height").value = rec.ground && rec.ground.camera_height_m != null ? rec.ground.camera_height_m : "";
  $("camera-height").placeholder = rec.ground && rec.ground.point_px ? "the record's ground point" : "";
  const ct = rec.conductor || {};
  $("conductor-type").value = ct.name ?? ct.mass_kg_per_m ?? "";
  $("range-sigma").value = listText(rec.range_sigma_m, 0.05);
  $("click-sigma").value = rec.click_sigma_px ?? 2.0;
  $("roll").value = rec.roll_deg ?? 0; $("pitch").value = rec.pitch_deg ?? 0;
  $("level-sigma").value = listText(rec.level_sigma_deg, "0.2, 0.2");
  await refreshFiles();
  $("camera").value = typeof rec.camera === "string" ? rec.camera : "__inline__";
  if (r.result) showResult(r.result, null); else clearResult();
  redraw();
  document.body.dataset.record = r.path; // opened: for tests and for the eye (the list)
}

// A conductor of the page from a record (k null) or one of its "conductors" entries.
function conductorFromEntry(e, k) {
  e = e && typeof e === "object" ? e : {};
  const ends = Array.isArray(e.ends_px) ? e.ends_px : [];
  const rg = Array.isArray(e.ranges_m) ? e.ranges_m : [];
  const c = newConductor(k === null ? "" : String(e.name ?? `conductor ${k + 1}`));
  c.ends = [0, 1].map((i) => (Array.isArray(ends[i]) && ends[i].length === 2 ? ends[i].map(Number) : null));
  c.r = [0, 1].map((i) => (rg[i] ?? "") === "" ? "" : String(rg[i]));
  if (k !== null) {
    c.extra = Object.assign({}, e);
    for (const key of ["name", "ends_px", "ranges_m"]) delete c.extra[key];
  }
  return c;
}

function listText(v, dflt) {
  if (v === undefined || v === null) return String(dflt);
  return Array.isArray(v) ? v.join(", ") : String(v);
}

// ------------------------------------------------------------------ record <-> page

function numberOrNull(id) {
  const t = $(id).value.trim();
  return t === "" ? null : Number(t);
}

function numberOrList(id) {
  const parts = $(id).value.split(/[,\s]+/).filter((t) => t !== "").map(Number);
  return parts.length === 1 ? parts[0] : parts;
}

// The record object the page sends: the opened record's fields (unknown
// ones kept, so that their warnings show) overridden by the page's inputs.
function recordFromPage() {
  const rec = Object.assign({}, S.base);
  rec.image = S.photo;
  const cam = $("camera").value;
  if (cam && cam !== "__inline__") rec.camera = cam;
  else if (cam !== "__inline__") delete rec.camera;
  inputsToRanges();
  const ends = (c) => c.ends.map((e) => (e ? [e[0], e[1]] : null));
  const ranges = (c) => c.r.map((t) => (String(t).trim() === "" ? null : Number(t)));
  delete rec.conductors; delete rec.ends_px; delete rec.ranges_m;
  if (isMulti()) {
    rec.conductors = S.conductors.map((c, k) => Object.assign({}, c.extra,
      { name: conductorLabel(c, k), ends_px: ends(c), ranges_m: ranges(c) }));
  } else {
    rec.ends_px = ends(S.conductors[0]);
    rec.ranges_m = ranges(S.conductors[0]);
  }
  groundAndConductor(rec);
  rec.click_sigma_px = numberOrNull("click-sigma");
  rec.range_sigma_m = numberOrList("range-sigma");
  rec.roll_deg = numberOrNull("roll");
  rec.pitch_deg = numberOrNull("pitch");
  rec.level_sigma_deg = numberOrList("level-sigma");
  for (const k of Object.keys(rec)) if (rec[k] === null && k !== "ends_px" && k !== "ranges_m") delete rec[k];
  return rec;
}

// "ground" and "conductor" from the optional inputs: the camera height above
// level ground (a clicked ground point of the opened record is kept while
// the input is empty), a built-in conductor's name or a mass in kg/m.
function groundAndConductor(rec) {
  const h = $("camera-height").value.trim();
  const g = S.base.ground;
  if (h !== "") {
    rec.ground = Object.assign({}, g && g.camera_height_m != null ? g : {}, { camera_height_m: Number(h) });
  } else if (!(g && g.point_px)) delete rec.ground;
  const t = $("conductor-type").value.trim();
  const c = S.base.conductor;
  if (t === "") delete rec.conductor;
  else if (Number.isFinite(Number(t))) {
    rec.conductor = Object.assign({}, c && c.mass_kg_per_m != null ? c : {}, { mass_kg_per_m: Number(t) });
  } else rec.conductor = { name: t };
}

function checkReady() {
  if (!S.photo) return "choose a photo first";
  const missing = S.conductors.findIndex((c) => !c.ends[0] || !c.ends[1]);
  if (missing >= 0) {
    selectConductor(missing);
    return isMulti()
      ? `click both attachment points of ${conductorLabel(S.conductors[missing], missing)} on the photo first (or remove it)`
      : "click both attachment points on the photo first";
  }
  if (!$("camera").value) return "choose a camera file (or calibrate one from chessboard photos)";
  return null;
}

// ------------------------------------------------------------------ results

function clearResult() {
  S.result = null; S.resultStale = false;
  $("result").classList.remove("stale");
  for (const id of ["status", "sag", "eng", "message", "timing", "result-json"]) $(id).textContent = "";
  $("status").className = "badge";
  $("warnings").replaceChildren(); $("budget").replaceChildren(); $("conductor-results").replaceChildren();
  $("sag").removeAttribute("data-sag-m");
  for (let i = 0; i < 3; i++) { const c = $(`inset${i}`); c.getContext("2d").clearRect(0, 0, c.width, c.height); }
}

// The CLI's summary line (sagjax.cli._summary_line), less the record's name.
function sagText(d) {
  if (d.status !== "ok" || d.sag_m == null) return "";
  let s = `sag ${d.sag_m.toFixed(3)} m`;
  if (d.interval_95_m) s += `, 95 % interval ${d.interval_95_m[0].toFixed(3)}-${d.interval_95_m[1].toFixed(3)} m`;
  if (d.sag_std_m != null) s += ` (std ${(d.sag_std_m * 100).toFixed(1)} cm)`;
  return s;
}

// The CLI's clearance and tension text (sagjax.cli._engineering_text), one
// item each.
function engParts(d) {
  const force = (v, scale, unit = true) => {
    const big = Math.abs(scale ?? v) >= 1000;
    return (big ? (v / 1000).toFixed(3) : v.toFixed(1)) + (unit ? (big ? " kN" : " N") : "");
  };
  const out = [];
  if (d.clearance_m != null) {
    let s = `clearance ${d.clearance_m.toFixed(3)} m`;
    if (d.clearance_interval_95_m) {
      const [lo, hi] = d.clearance_interval_95_m;
      s += `, 95 % interval ${lo.toFixed(3)}-${hi.toFixed(3)} m`;
    }
    out.push(s + `, lowest point ${d.clearance_at_m.toFixed(2)} m from end 1`);
  }
  if (d.horizontal_tension_n != null) {
    let s = `horizontal tension ${force(d.horizontal_tension_n)}`;
    if (d.horizontal_tension_interval_95_n) {
      const [lo, hi] = d.horizontal_tension_interval_95_n;
      s += `, 95 % interval ${force(lo, hi, false)}-${force(hi, hi)}`;
    }
    out.push(s + (d.model === "parabola" ? " (parabolic approximation)" : ""));
  }
  return out;
}

function messageText(d) {
  const diag = d.diagnostics || {};
  let msg = d.message || "";
  if (d.status === "ok" && diag.span_m) {
    msg += `\n[${d.method}, ${d.model}, wire seen along ${Math.round(100 * diag.support_fraction)} % of the curve, span ${diag.span_m.toFixed(2)} m]`;
  }
  return msg;
}

function showResult(d, seconds) {
  clearResult();
  S.result = d; S.resultStale = false;
  $("timing").textContent = seconds != null ? `answered in ${seconds.toFixed(2)} s` : "saved result";
  $("result-json").textContent = JSON.stringify(d, null, 1);
  if (Array.isArray(d)) { showConductorResults(d); return; }
  $("status").textContent = d.status;
  $("status").className = `badge ${statusClass(d.status)}`;
  $("sag").textContent = sagText(d);
  $("eng").replaceChildren(...engParts(d).map((t) => Object.assign(document.createElement("div"), { textContent: t })));
  if (d.sag_m != null) $("sag").dataset.sagM = String(d.sag_m); else $("sag").removeAttribute("data-sag-m");
  const diag = d.diagnostics || {};
  let msg = messageText(d);
  if (d.status !== "ok" && (diag.segments || []).length) {
    msg += "\n\nOn the photo, the curve is green where it lies on the wire, orange where it runs beside one, red dashed where no wire is seen.";
  }
  $("message").textContent = msg;
  $("warnings").replaceChildren(...(d.warnings || []).map((w) => {
    const li = document.createElement("li"); li.textContent = `warning: ${w}`; return li;
  }));
  showBudget(d.budget || []);
  redraw();
  drawInsets(d).catch(() => {});
}

// Several conductors: one block each (name, status, sag and interval,
// clearance and tension, message, warnings), in the conductor's colour; the
// budget and the insets are those of the selected conductor. A record that
// could not be measured at all is one error block.
function showConductorResults(ds) {
  const n_ok = ds.filter((d) => d.status === "ok").length;
  const whole = ds.length === 1 && ds[0].conductor == null;
  $("status").textContent = whole ? ds[0].status : `${ds.length} conductors, ${n_ok} ok`;
  $("status").className = `badge ${statusClass(whole ? ds[0].status : n_ok === ds.length ? "ok" : "refused")}`;
  const blocks = ds.map((d, k) => {
    const b = document.createElement("div");
    b.className = "cond-result";
    b.dataset.index = String(k);
    if (d.conductor != null) b.dataset.conductor = d.conductor;
    b.style.borderLeftColor = COLOURS[k % COLOURS.length];
    const head = document.createElement("div");
    const badge = Object.assign(document.createElement("span"), { className: `badge status ${statusClass(d.status)}`, textContent: d.status });
    head.append(Object.assign(document.createElement("strong"), { textContent: (d.conductor ?? "record") + " " }), badge);
    const sag = Object.assign(document.createElement("div"), { className: "sag", textContent: sagText(d) });
    if (d.sag_m != null) sag.dataset.sagM = String(d.sag_m);
    const eng = document.createElement("div");
    eng.className = "eng";
    eng.replaceChildren(...engParts(d).map((t) => Object.assign(document.createElement("div"), { textContent: t })));
    const msg = Object.assign(document.createElement("div"), { className: "message", textContent: messageText(d) });
    const warns = document.createElement("ul");
    warns.replaceChildren(...(d.warnings || []).map((w) => Object.assign(document.createElement("li"), { textContent: `warning: ${w}` })));
    b.append(head, sag, eng, msg, warns);
    b.onclick = () => { if (k < S.conductors.length) selectConductor(k); };
    return b;
  });
  $("conductor-results").replaceChildren(...blocks);
  highlightResult();
  redraw();
}

// The selected conductor's block, budget and insets.
function highlightResult() {
  if (!Array.isArray(S.result)) return;
  for (const b of $("conductor-results").children) b.classList.toggle("active", b.dataset.index === String(S.active));
  const d = activeResult();
  showBudget((d && d.budget) || [], d && d.conductor);
  if (d) drawInsets(d).catch(() => {});
}

function showBudget(rows, conductor) {
  const top = rows.slice().sort((a, b) => b.contribution_m - a.contribution_m).slice(0, 8);
  const max = Math.max(1e-12, ...top.map((r) => r.contribution_m));
  const title = "uncertainty budget (sag, mm)" + (conductor != null ? `: ${conductor}` : "");
  const out = top.length ? [Object.assign(document.createElement("h2"), { textContent: title })] : [];
  for (const r of top) {
    const row = document.createElement("div"); row.className = "row";
    const name = document.createElement("span"); name.textContent = r.input;
    const bar = document.createElement("div"); bar.className = "bar";
    bar.style.width = `${(100 * r.contribution_m) / max}%`;
    const val = document.createElement("span"); val.textContent = (1000 * r.contribution_m).toFixed(1);
    row.append(name, bar, val); out.push(row);
  }
  $("budget").replaceChildren(...out);
}

// Insets as in the overlay picture: both ends and the point of largest sag,
// from full-resolution crops.
function sagPoint(curve, ends) {
  const [[x1, y1], [x2, y2]] = ends;
  let best = 0, bestD = -Infinity;
  curve.forEach(([x, y], i) => {
    const t = Math.min(1, Math.max(0, (x - x1) / (x2 - x1 + 1e-12)));
    const d = y - (y1 + t * (y2 - y1));
    if (d > bestD) { bestD = d; best = i; }
  });
  return curve[best];
}

// body[data-insets] says when the insets are drawn (for tests and screenshots).
async function drawInsets(d) {
  delete document.body.dataset.insets;
  const curve = d.curve_px || [];
  const used = d.ends_px && d.ends_px.every((p) => p.every(Number.isFinite)) ? d.ends_px : null;
  if (!used || curve.length < 2) { document.body.dataset.insets = "none"; return; }
  const spots = [used[0], sagPoint(curve, used), used[1]];
  const half = Math.max(12, 0.012 * Math.max(S.W, S.H));
  await Promise.all(spots.map(async ([px, py], i) => {
    const c = $(`inset${i}`);
    const x0 = Math.max(0, Math.floor(px - 1.5 * half)), y0 = Math.max(0, Math.floor(py - half));
    const w = Math.ceil(3 * half), h = Math.ceil(2 * half);
    const q = `path=${encodeURIComponent(S.photo)}&x=${x0}&y=${y0}&w=${w}&h=${h}&max_px=600`;
    const { bitmap, headers } = await bitmapOf(`/api/crop?${q}`);
    const [cx0, cy0, cw, ch] = headers.get("X-Crop").split(",").map(Number);
    const crop = { bitmap, x0: cx0, y0: cy0, w: cw, h: ch };
    const s = c.width / (3 * half);
    const v = { s, ox: c.width / 2 - (px + 0.5) * s, oy: c.height / 2 - (py + 0.5) * s };
    drawScene(c.getContext("2d"), v, c.width, c.height, crop);
  }));
  if (activeResult() === d) document.body.dataset.insets = "drawn";
}

// ------------------------------------------------------------------ actions

async function measure() {
  showError("");
  const why = checkReady();
  if (why) { showError(why); return; }
  const rec = recordFromPage();
  rec.uncertainty = $("uncertainty").value;
  $("measure").disabled = true; S.measuring = true;
  $("status").textContent = "measuring…"; $("status").className = "badge busy";
  const t0 = performance.now();
  try {
    const d = await postJSON("/api/measure", rec);
    showResult(d, (performance.now() - t0) / 1000);
  } catch (e) {
    $("status").textContent = ""; $("status").className = "badge";
    showError(e.message);
  } finally {
    $("measure").disabled = false; S.measuring = false;
  }
}

async function save() {
  showError("");
  const why = checkReady();
  if (why) { showError(why); return; }
  const rec = recordFromPage();
  rec.uncertainty = $("uncertainty").value;
  const body = { record: rec, path: $("record-path").value.trim() || undefined, overwrite: false };
  $("save").disabled = true;
  try {
    let r;
    try {
      r = await postJSON("/api/save", body);
    } catch (e) {
      if (e.status !== 409 || !window.confirm(e.message)) throw e;
      r = await postJSON("/api/save", Object.assign(body, { overwrite: true }));
    }
    S.recordPath = r.path; S.base = Object.assign({}, rec);
    for (const k of ["uncertainty", "conductors"]) delete S.base[k];
    $("record-path").value = r.path;
    $("saved").textContent = `saved ${r.path}, ${r.result_path}` + (r.plot ? `, ${r.plot}` : "");
    showResult(r.result, null);
    await refreshFiles();
  } catch (e) {
    showError(e.message);
  } finally {
    $("save").disabled = false;
  }
}

async function upload(file) {
  showError("");
  try {
    const r = await apiJSON(`/api/upload?name=${encodeURIComponent(file.name)}`, { method: "PUT", body: file });
    await refreshFiles();
    await openPhoto(r.path, true);
  } catch (e) { showError(e.message); }
}

async function calibrateCamera() {
  showError("");
  const images = [...$("calib-photos").querySelectorAll("input:checked")].map((cb) => cb.value);
  $("calibrate").disabled = true;
  $("calib-summary").textContent = "calibrating…";
  try {
    const r = await postJSON("/api/calibrate", {
      images, board: $("board").value, square_mm: Number($("square-mm").value), out: $("calib-out").value,
    });
    $("calib-summary").textContent = `wrote ${r.camera}\n${r.summary}`;
    await refreshFiles();
    $("camera").value = r.camera;
    markStale();
  } catch (e) {
    $("calib-summary").textContent = ""; showError(e.message);
  } finally { $("calibrate").disabled = false; }
}

async function pollWarm() {
  try {
    const st = await apiJSON("/api/status");
    const w = $("warm");
    $("conductor-types").replaceChildren(...(st.conductor_types || []).map((n) => new Option(n)));
    if (st.warm) {
      w.textContent = "ready"; w.className = "badge ok";
      w.title = st.warm_up.note + (st.warm_up.seconds != null ? ` (${st.warm_up.seconds.toFixed(1)} s)` : "");
      document.body.dataset.warm = "1";
      return;
    }
    const sizes = (st.warm_up.sizes || []).map((s) => `${s[0]}×${s[1]}`).join(", ");
    w.textContent = `warming up${sizes ? " for " + sizes : ""}…`;
  } catch (e) { showError(e.message); return; }
  setTimeout(pollWarm, 1000);
}

// ------------------------------------------------------------------ start

window.sagjax = { imageToClient, clientToImage, photoToCanvas, canvasToPhoto, state: S, recordFromPage, openRecord, openPhoto, selectConductor, rails, railGapPx };

setupViewer();
renderConductors();
$("add-conductor").onclick = addConductor;
$("measure").onclick = measure;
$("save").onclick = save;
$("calibrate").onclick = calibrateCamera;
$("upload").onchange = (ev) => ev.target.files[0] && upload(ev.target.files[0]);
refreshFiles().then(() => {
  document.body.dataset.loaded = "1";
  const sel = $("camera");
  if (sel.options.length === 1) sel.value = sel.options[0].value;
}).catch((e) => showError(e.message));
pollWarm();

// rectify pick: the page. Plain JavaScript, no build step, no library.
//
// Coordinates. Image points are (col, row) with pixel centres at integers and y down
// (DESIGN.md). The view maps pixel EDGE coordinates u = col + 0.5, v = row + 0.5 to canvas
// CSS pixels: sx = (u - view.u0) * view.zoom, sy = (v - view.v0) * view.zoom, so the
// centre of pixel (c, r) is drawn, and picked, at ((c + 0.5 - u0) * zoom, ...).
// A pyramid level of scale s has pixel k over full pixels s*k .. s*k + s - 1, i.e. edges
// u = s*k .. s*(k + 1) (rectify/pick/tiles.py). The fit is the server's: the table shows
// the report of PUT /api/points, the rectify solve --json numbers.
"use strict";
(function () {
  const TOKEN = document.querySelector('meta[name="rectify-token"]').content;
  const $ = (id) => document.getElementById(id);
  const canvas = $("canvas"), ctx = canvas.getContext("2d");
  const loupe = $("loupe"), lctx = loupe.getContext("2d");
  const LOUPE = 176, HIT = 8, DRAG_START = 4, MAX_TILES = 600;

  const S = {
    image: null, points: [], report: null, error: null, selected: -1, threeD: false,
    view: { zoom: 1, u0: 0, v0: 0 }, mouse: null, drag: null, undo: [],
    syncing: false, again: false, edits: 0, answered: 0, overview: null, tiles: new Map(),
    previewBusy: false, previewAgain: false, previewShown: 0, output: "",
  };

  // ------------------------------------------------------------------ server

  function api(method, path, body) {
    const opts = { method, headers: { "X-Rectify-Token": TOKEN } };
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    return fetch(path, opts).then((r) => r.json().then((doc) => ({ status: r.status, doc })));
  }

  function withToken(path) {
    return path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(TOKEN);
  }

  function status(text, isError) {
    const el = $("status");
    el.textContent = text;
    el.className = isError ? "error" : "";
  }

  function pointsBody() {
    return { points: S.points.map((p) => ({ name: p.name, image: p.image, object: p.object,
                                             enabled: p.enabled })) };
  }

  // One PUT in flight; edits made meanwhile are sent when it answers.
  function sync() {
    S.edits += 1;
    if (S.syncing) { S.again = true; return; }
    S.syncing = true;
    const sent = S.edits;
    api("PUT", "api/points", pointsBody()).then(({ status: code, doc }) => {
      if (code === 200) { S.report = doc; S.error = null; }
      else if (code === 422) { S.report = null; S.error = doc.error; }
      else { S.error = doc.error; status(doc.error, true); }
      if (code === 200 || code === 422) {
        if ($("status").className === "error") status(`${S.points.length} points`);
        refreshPreview();
      }
      S.answered = sent;
    }).catch((e) => { S.error = String(e); status(S.error, true); })
      .finally(() => {
        S.syncing = false;
        refresh();
        if (S.again) { S.again = false; S.edits -= 1; sync(); }
      });
  }

  function refreshPreview() {
    if (!S.report) { $("preview").hidden = true; return; }
    if (S.previewBusy) { S.previewAgain = true; return; }
    S.previewBusy = true;
    const img = $("preview"), wrap = $("preview-wrap");
    const width = Math.max(16, Math.min(2048, Math.round(wrap.clientWidth * devicePixelRatio)));
    const done = () => {
      img.hidden = !S.report;
      S.previewBusy = false;
      S.previewShown += 1;
      if (S.previewAgain) { S.previewAgain = false; refreshPreview(); }
    };
    img.onload = done;
    img.onerror = done;
    img.src = withToken(`api/preview?width=${width}&v=${S.edits}`);
  }

  // ------------------------------------------------------------------ view

  function imageAt(sx, sy, view = S.view) {
    return [sx / view.zoom + view.u0 - 0.5, sy / view.zoom + view.v0 - 0.5];
  }

  function screenAt(col, row, view = S.view) {
    return [(col + 0.5 - view.u0) * view.zoom, (row + 0.5 - view.v0) * view.zoom];
  }

  function size() {
    return [canvas.clientWidth, canvas.clientHeight];
  }

  function fit() {
    const [w, h] = size();
    const zoom = Math.min(w / S.image.width, h / S.image.height);
    S.view = { zoom, u0: (S.image.width - w / zoom) / 2, v0: (S.image.height - h / zoom) / 2 };
    draw();
  }

  function zoomAt(factor, sx, sy) {
    const v = S.view, u = sx / v.zoom + v.u0, w = sy / v.zoom + v.v0;
    const zoom = Math.max(0.01, Math.min(64, v.zoom * factor));
    S.view = { zoom, u0: u - sx / zoom, v0: w - sy / zoom };
    draw();
  }

  function resize() {
    const dpr = devicePixelRatio || 1;
    for (const c of [canvas]) {
      c.width = Math.round(c.clientWidth * dpr);
      c.height = Math.round(c.clientHeight * dpr);
    }
    loupe.width = LOUPE * dpr;
    loupe.height = LOUPE * dpr;
    draw();
  }

  // ------------------------------------------------------------------ drawing

  function tile(level, col, row) {
    const key = `${level}/${col}/${row}`;
    let t = S.tiles.get(key);
    if (!t) {
      t = { img: new Image(), ready: false };
      t.img.onload = () => { t.ready = true; scheduleDraw(); };
      t.img.src = withToken(`api/tile?level=${level}&col=${col}&row=${row}`);
      S.tiles.set(key, t);
      if (S.tiles.size > MAX_TILES) S.tiles.delete(S.tiles.keys().next().value);
    }
    return t;
  }

  // The level whose pixels are about one screen pixel: scale 2^L <= 1 / zoom.
  function levelFor(zoom) {
    const scale = S.image.overview.scale;
    let level = 0;
    while (2 ** (level + 1) <= 1 / zoom && level + 1 < S.image.levels) level += 1;
    // -1: the overview is fine enough (but pixels seen magnified come from level 0's
    // lossless tiles)
    return 2 ** level >= scale && !(level === 0 && zoom >= 1) ? -1 : level;
  }

  function drawImage(c, view, w, h) {
    const im = S.image, ov = im.overview;
    c.save();
    c.fillStyle = "#333";
    c.fillRect(0, 0, w, h);
    const [x0, y0] = [(0 - view.u0) * view.zoom, (0 - view.v0) * view.zoom];
    c.beginPath();
    c.rect(x0, y0, im.width * view.zoom, im.height * view.zoom);
    c.clip();
    if (S.overview) {
      c.imageSmoothingEnabled = view.zoom * ov.scale < 1.5;
      c.drawImage(S.overview, (ov.origin[0] - view.u0) * view.zoom,
                  (ov.origin[1] - view.v0) * view.zoom, ov.width * ov.scale * view.zoom,
                  ov.height * ov.scale * view.zoom);
    }
    const level = levelFor(view.zoom);
    let missing = 0;
    if (level >= 0) {
      const s = 2 ** level, span = im.tile * s;
      c.imageSmoothingEnabled = view.zoom * s < 1.5;
      const [ua, va] = [view.u0, view.v0], [ub, vb] = [view.u0 + w / view.zoom,
                                                        view.v0 + h / view.zoom];
      const cols = Math.ceil(im.width / span), rows = Math.ceil(im.height / span);
      for (let r = Math.max(0, Math.floor(va / span)); r < Math.min(rows, Math.ceil(vb / span)); r++) {
        for (let q = Math.max(0, Math.floor(ua / span)); q < Math.min(cols, Math.ceil(ub / span)); q++) {
          const t = tile(level, q, r);
          if (!t.ready) { missing += 1; continue; }
          c.drawImage(t.img, (q * span - view.u0) * view.zoom, (r * span - view.v0) * view.zoom,
                      t.img.naturalWidth * s * view.zoom, t.img.naturalHeight * s * view.zoom);
        }
      }
    }
    c.restore();
    return missing;
  }

  function reportOf(p) {
    if (!S.report) return null;
    return S.report.points.find((q) => q.name === p.name) || null;
  }

  // Residual vectors: observed - fitted, drawn from the point towards the fitted position,
  // times a factor from 1, 2, 5 x 10^k bringing the largest to about 40 screen pixels.
  function residualFactor() {
    let most = 0;
    for (const p of S.points) {
      const r = reportOf(p);
      if (r && r.residual && p.enabled) most = Math.max(most, Math.hypot(...r.residual));
    }
    if (!(most > 0)) return 0;
    const want = 40 / (most * S.view.zoom);
    const exp = 10 ** Math.floor(Math.log10(want));
    const factor = [5, 2, 1].map((m) => m * exp).find((f) => f <= want) || exp;
    return Math.max(1, factor);
  }

  function drawPoints(c, view, labels) {
    const factor = residualFactor();
    S.points.forEach((p, i) => {
      const [x, y] = screenAt(p.image[0], p.image[1], view);
      const r = reportOf(p);
      const colour = !p.enabled ? "#bbb" : p.object === null ? "#ffa000" : "#00e5ff";
      if (labels && r && r.residual && factor > 0) {
        c.strokeStyle = r.rejected || !p.enabled ? "#f0f" : "#ff3030";
        c.lineWidth = 2;
        c.beginPath();
        c.moveTo(x, y);
        c.lineTo(x - r.residual[0] * factor * view.zoom, y - r.residual[1] * factor * view.zoom);
        c.stroke();
      }
      c.strokeStyle = i === S.selected ? "#fff" : colour;
      c.lineWidth = i === S.selected ? 2 : 1.25;
      c.beginPath();
      c.arc(x, y, 6, 0, 2 * Math.PI);
      c.moveTo(x - 10, y); c.lineTo(x - 3, y); c.moveTo(x + 3, y); c.lineTo(x + 10, y);
      c.moveTo(x, y - 10); c.lineTo(x, y - 3); c.moveTo(x, y + 3); c.lineTo(x, y + 10);
      c.stroke();
      if (labels) {
        c.font = "12px system-ui, sans-serif";
        c.fillStyle = "rgba(0,0,0,.6)";
        const wText = c.measureText(p.name).width;
        c.fillRect(x + 8, y - 20, wText + 6, 15);
        c.fillStyle = colour;
        c.fillText(p.name, x + 11, y - 8);
      }
    });
    return factor;
  }

  let drawPending = false;
  function scheduleDraw() {
    if (!drawPending) { drawPending = true; requestAnimationFrame(() => { drawPending = false; draw(); }); }
  }

  function draw() {
    if (!S.image) return;
    const dpr = devicePixelRatio || 1, [w, h] = size();
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    S.missing = drawImage(ctx, S.view, w, h);
    const factor = drawPoints(ctx, S.view, true);
    $("legend").textContent = (factor > 0 ? `residual vectors × ${factor} · ` : "") +
      `zoom ${S.view.zoom >= 1 ? S.view.zoom.toFixed(2) : "1/" + (1 / S.view.zoom).toFixed(2)}`;
    drawLoupe();
  }

  // The loupe: full-resolution pixels around the pointer, 4 times the view's zoom and at
  // least 8 screen pixels per image pixel, with a crosshair on the pointer's position.
  function drawLoupe() {
    const dpr = devicePixelRatio || 1;
    lctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    loupe.classList.toggle("off", !S.mouse);
    $("loupe-text").classList.toggle("off", !S.mouse);
    if (!S.mouse) { S.loupeMissing = 0; return; }
    // in the corner across from the pointer, never over what it points at
    const [sx, sy] = screenAt(...S.mouse), [w, h] = size();
    for (const el of [loupe, $("loupe-text")]) {
      el.classList.toggle("right", sx < w / 2);
      el.classList.toggle("top", sy > h / 2);
    }
    const zoom = Math.max(8, S.view.zoom * 4);
    const [col, row] = S.mouse;
    const view = { zoom, u0: col + 0.5 - LOUPE / 2 / zoom, v0: row + 0.5 - LOUPE / 2 / zoom };
    S.loupeMissing = drawImage(lctx, view, LOUPE, LOUPE);
    drawPoints(lctx, view, false);
    const m = LOUPE / 2;
    lctx.strokeStyle = "rgba(255,0,0,.9)";
    lctx.lineWidth = 1;
    lctx.beginPath();
    lctx.moveTo(0, m); lctx.lineTo(m - 4, m); lctx.moveTo(m + 4, m); lctx.lineTo(LOUPE, m);
    lctx.moveTo(m, 0); lctx.lineTo(m, m - 4); lctx.moveTo(m, m + 4); lctx.lineTo(m, LOUPE);
    lctx.stroke();
    $("loupe-text").textContent = `col ${col.toFixed(2)}  row ${row.toFixed(2)}`;
  }

  // ------------------------------------------------------------------ table

  const fmt = (v, d = 3) => (v === null || v === undefined || !isFinite(v) ? "–" : v.toFixed(d));

  function cell(tr, text, cls, data) {
    const td = document.createElement("td");
    td.textContent = text;
    if (cls) td.className = cls;
    if (data !== undefined) td.dataset.value = JSON.stringify(data);
    tr.appendChild(td);
    return td;
  }

  function input(tr, value, cls, onInput, field) {
    const td = document.createElement("td");
    if (cls.includes("z")) td.className = "z";
    const el = document.createElement("input");
    el.className = cls;
    el.value = value;
    el.dataset.field = field;
    el.spellcheck = false;
    el.addEventListener("focus", () => { el.dataset.before = JSON.stringify(S.points); });
    el.addEventListener("input", () => {
      if (el.dataset.before) { S.undo.push(el.dataset.before); el.dataset.before = ""; }
      onInput(el.value);
    });
    td.appendChild(el);
    tr.appendChild(td);
    return el;
  }

  function objectFrom(tr) {
    const keys = S.threeD ? ["x", "y", "z"] : ["x", "y"];
    const values = keys.map((k) => tr.querySelector(`input[data-field="${k}"]`).value.trim());
    if (values.some((v) => v === "" || !isFinite(Number(v)))) return null;
    return values.map(Number);
  }

  function worstName() {
    const w = S.report && S.report.worst;
    return w && w.exceeds ? w.name : null;
  }

  // The rows, their fields filled from the points: after a change of the list itself.
  function renderTable() {
    const body = document.querySelector("#points tbody");
    body.textContent = "";
    S.points.forEach((p, i) => {
      const tr = document.createElement("tr");
      tr.dataset.index = i;
      const tdOn = document.createElement("td");
      const on = document.createElement("input");
      on.type = "checkbox";
      on.dataset.field = "enabled";
      on.addEventListener("change", () => { edit(); p.enabled = on.checked; sync(); refresh(); });
      tdOn.appendChild(on);
      tr.appendChild(tdOn);
      input(tr, p.name, "name", (v) => { p.name = v.trim(); sync(); refresh(); }, "name");
      cell(tr, "", "col");
      cell(tr, "", "row");
      ["x", "y", "z"].forEach((k, j) => {
        const v = p.object && p.object[j] !== undefined ? String(p.object[j]) : "";
        input(tr, v, "num" + (k === "z" ? " z" : ""), () => { p.object = objectFrom(tr); sync(); refresh(); }, k);
      });
      cell(tr, "", "res");
      cell(tr, "", "std");
      cell(tr, "", "loo");
      cell(tr, "", "flag");
      tr.addEventListener("mousedown", (e) => { if (e.target.tagName !== "INPUT") select(i); });
      body.appendChild(tr);
    });
    refreshRows();
  }

  function setCell(td, text, data) {
    td.textContent = text;
    td.dataset.value = JSON.stringify(data === undefined ? null : data);
  }

  // What the fit and the positions say, into the rows as they are (fields left alone).
  function refreshRows() {
    const worst = worstName();
    document.querySelectorAll("#points tbody tr").forEach((tr) => {
      const i = Number(tr.dataset.index), p = S.points[i];
      if (!p) return;
      tr.dataset.name = p.name;
      tr.className = [i === S.selected ? "selected" : "", p.enabled ? "" : "disabled",
                      p.object === null ? "pending" : ""].join(" ");
      tr.querySelector('input[data-field="enabled"]').checked = p.enabled;
      const td = (cls) => tr.querySelector(`td.${cls}`);
      setCell(td("col"), fmt(p.image[0]), p.image[0]);
      setCell(td("row"), fmt(p.image[1]), p.image[1]);
      const r = reportOf(p);
      const v = r && r.residual, std = r && r.standardized, loo = r && r.leave_one_out;
      setCell(td("res"), v ? fmt(Math.hypot(...v)) : "–", v);
      setCell(td("std"), std && !std.includes(null) ? fmt(Math.max(...std.map(Math.abs)), 2) : "–", std);
      setCell(td("loo"), loo && !loo.includes(null) ? fmt(Math.hypot(...loo)) : "–", loo);
      const flag = !p.enabled ? "check" : p.object === null ? "no x, y" :
        r && r.rejected ? "rejected" : p.name === worst ? "blunder?" : "";
      setCell(td("flag"), flag, flag);
    });
    renderStats();
  }

  function refresh() { refreshRows(); draw(); }

  function renderStats() {
    const el = $("stats"), rep = S.report;
    if (!rep) {
      el.innerHTML = "";
      const span = document.createElement("span");
      span.className = "error";
      span.textContent = S.error || "";
      el.appendChild(span);
      return;
    }
    const crit = rep.worst ? `, critical |std| ${fmt(rep.worst.critical, 2)}` : "";
    el.textContent = `${rep.model}: ${rep.n_points} points, redundancy ${rep.redundancy}${crit} · ` +
      `RMS ${fmt(rep.rms)} px · σ0 ${fmt(rep.sigma0)} · leave-one-out RMS ${fmt(rep.leave_one_out_rms)} px`;
    el.dataset.rms = JSON.stringify(rep.rms);
    el.dataset.sigma0 = JSON.stringify(rep.sigma0);
  }

  // ------------------------------------------------------------------ editing

  function edit() { S.undo.push(JSON.stringify(S.points)); if (S.undo.length > 200) S.undo.shift(); }

  function undo() {
    if (!S.undo.length) return;
    S.points = JSON.parse(S.undo.pop());
    S.selected = Math.min(S.selected, S.points.length - 1);
    renderTable(); draw(); sync();
  }

  function select(i) { S.selected = i; refresh(); }

  function freeName() {
    const names = new Set(S.points.map((p) => p.name));
    let k = S.points.length + 1;
    while (names.has(`P${k}`)) k += 1;
    return `P${k}`;
  }

  function addPoint(col, row) {
    edit();
    S.points.push({ name: freeName(), image: [col, row], object: null, enabled: true });
    S.selected = S.points.length - 1;
    renderTable(); draw(); sync();
    const field = document.querySelector(`#points tr[data-index="${S.selected}"] input[data-field="name"]`);
    field.focus();
    field.select();
    field.scrollIntoView({ block: "nearest" });
  }

  function removeSelected() {
    if (S.selected < 0) return;
    edit();
    S.points.splice(S.selected, 1);
    S.selected = Math.min(S.selected, S.points.length - 1);
    renderTable(); draw(); sync();
  }

  function toggleSelected() {
    if (S.selected < 0) return;
    edit();
    S.points[S.selected].enabled = !S.points[S.selected].enabled;
    refresh(); sync();
  }

  function nudge(dc, dr) {
    if (S.selected < 0) return;
    edit();
    const p = S.points[S.selected];
    p.image = [p.image[0] + dc, p.image[1] + dr];
    refresh(); sync();
  }

  function hit(sx, sy) {
    let best = -1, dist = HIT;
    S.points.forEach((p, i) => {
      const [x, y] = screenAt(p.image[0], p.image[1]);
      const d = Math.hypot(x - sx, y - sy);
      if (d <= dist) { best = i; dist = d; }
    });
    return best;
  }

  function local(e) {
    const rect = canvas.getBoundingClientRect();
    return [e.clientX - rect.left, e.clientY - rect.top];
  }

  canvas.addEventListener("pointerdown", (e) => {
    if (!S.image) return;
    canvas.focus();
    canvas.setPointerCapture(e.pointerId);
    const [sx, sy] = local(e), i = e.button === 0 ? hit(sx, sy) : -1;
    if (i >= 0) {
      const p = S.points[i], [px, py] = screenAt(p.image[0], p.image[1]);
      S.drag = { kind: "move", index: i, dx: px - sx, dy: py - sy, before: JSON.stringify(S.points),
                 moved: false };
      select(i);
    } else {
      S.drag = { kind: "pan", sx, sy, view: { ...S.view }, moved: e.button !== 0 };
    }
  });

  canvas.addEventListener("pointermove", (e) => {
    if (!S.image) return;
    const [sx, sy] = local(e);
    S.mouse = imageAt(sx, sy);
    const d = S.drag;
    if (d && d.kind === "move") {
      d.moved = true;
      S.points[d.index].image = imageAt(sx + d.dx, sy + d.dy);
      S.mouse = S.points[d.index].image;
      refresh(); sync();
    } else if (d && d.kind === "pan") {
      if (Math.hypot(sx - d.sx, sy - d.sy) > DRAG_START) d.moved = true;
      if (d.moved) {
        S.view = { zoom: d.view.zoom, u0: d.view.u0 - (sx - d.sx) / d.view.zoom,
                   v0: d.view.v0 - (sy - d.sy) / d.view.zoom };
        draw();
      }
    } else {
      drawLoupe();
    }
  });

  canvas.addEventListener("pointerup", (e) => {
    const d = S.drag;
    S.drag = null;
    if (!d) return;
    const [sx, sy] = local(e);
    if (d.kind === "move" && d.moved) {
      S.undo.push(d.before);
      S.points[d.index].image = imageAt(sx + d.dx, sy + d.dy);
      refresh(); sync();
    } else if (d.kind === "pan" && !d.moved && e.button === 0) {
      const [col, row] = imageAt(sx, sy);
      addPoint(col, row);
    }
  });

  canvas.addEventListener("pointerleave", () => { if (!S.drag) { S.mouse = null; drawLoupe(); } });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const [sx, sy] = local(e);
    zoomAt(e.deltaY < 0 ? 1.25 : 0.8, sx, sy);
  }, { passive: false });

  document.addEventListener("keydown", (e) => {
    const inField = e.target.tagName === "INPUT" && e.target.type !== "checkbox";
    const key = e.key, ctrl = e.ctrlKey || e.metaKey;
    if (ctrl && key === "s") { e.preventDefault(); save(false); return; }
    if (inField) {
      if (key === "Escape" || key === "Enter") { e.target.blur(); canvas.focus(); }
      return;
    }
    const [w, h] = size(), step = e.shiftKey ? 0.1 : 1;
    const actions = {
      Delete: removeSelected, Backspace: removeSelected, e: toggleSelected, u: undo,
      "+": () => zoomAt(1.25, w / 2, h / 2), "=": () => zoomAt(1.25, w / 2, h / 2),
      "-": () => zoomAt(0.8, w / 2, h / 2), "0": fit, "1": () => zoomAt(1 / S.view.zoom, w / 2, h / 2),
      s: () => save(false), n: () => select(S.points.length ? (S.selected + 1) % S.points.length : -1),
      p: () => select(S.points.length ? (S.selected - 1 + S.points.length) % S.points.length : -1),
      ArrowLeft: () => nudge(-step, 0), ArrowRight: () => nudge(step, 0),
      ArrowUp: () => nudge(0, -step), ArrowDown: () => nudge(0, step),
      "?": () => { $("help").hidden = !$("help").hidden; },
    };
    const action = ctrl && key === "z" ? undo : ctrl ? null : actions[key.length === 1 ? key.toLowerCase() : key]
      || actions[key];
    if (action) { e.preventDefault(); action(); }
  });

  // ------------------------------------------------------------------ files

  function save(overwrite) {
    const path = $("save-path").value.trim();
    $("confirm").hidden = true;
    api("POST", "api/save", { path, overwrite }).then(({ status: code, doc }) => {
      if (code === 200) { S.output = doc.saved; status(`saved ${doc.saved} (${doc.points} points)`); }
      else if (code === 409) {
        $("confirm-text").textContent = `${path} exists already.`;
        $("confirm").hidden = false;
        status(`${path} exists: replace it?`);
      } else status(doc.error, true);
    });
  }

  function load() {
    const path = $("load-path").value.trim();
    api("POST", "api/load", { path }).then(({ status: code, doc }) => {
      if (code !== 200) { status(doc.error, true); return; }
      edit();
      start(doc, false);
      status(`loaded ${path} (${doc.points.length} points)`);
    });
  }

  function survey(file) {
    file.text().then((text) => api("POST", "api/survey", { text })).then(({ status: code, doc }) => {
      if (code !== 200) { status(doc.error, true); return; }
      edit();
      const found = [], missing = [];
      for (const p of S.points) {
        const xyz = doc.coordinates[p.name];
        if (xyz) { p.object = xyz; found.push(p.name); } else missing.push(p.name);
      }
      if (found.some((n) => doc.coordinates[n].length === 3)) setThreeD(true);
      status(`object coordinates of ${found.length} points from ${file.name}` +
             (missing.length ? `; not in it: ${missing.join(", ")}` : ""));
      renderTable(); draw(); sync();
    });
  }

  function setThreeD(on) {
    S.threeD = on;
    $("three-d").checked = on;
    document.body.classList.toggle("three-d", on);
  }

  $("save").addEventListener("click", () => save(false));
  $("confirm-yes").addEventListener("click", () => save(true));
  $("confirm-no").addEventListener("click", () => { $("confirm").hidden = true; status("not saved"); });
  $("load").addEventListener("click", load);
  $("survey").addEventListener("change", (e) => { if (e.target.files[0]) survey(e.target.files[0]); });
  $("three-d").addEventListener("change", (e) => {
    setThreeD(e.target.checked);
    document.querySelectorAll("#points tbody tr").forEach((tr) => {
      S.points[Number(tr.dataset.index)].object = objectFrom(tr);
    });
    sync(); refresh();
  });
  $("help-button").addEventListener("click", () => { $("help").hidden = !$("help").hidden; });
  new ResizeObserver(resize).observe($("view"));

  // ------------------------------------------------------------------ start

  function start(state, first) {
    S.image = state.image;
    S.points = state.points;
    S.report = state.report && !state.report.error ? state.report : null;
    S.error = state.report && state.report.error ? state.report.error : null;
    S.selected = -1;
    if (first) {
      $("image-name").textContent = `${state.image.name} (${state.image.width} × ${state.image.height} px)`;
      $("save-path").value = state.output;
      S.output = state.output;
    }
    setThreeD(S.points.some((p) => p.object && p.object.length === 3));
    renderTable();
    refreshPreview();
    draw();
  }

  api("GET", "api/state").then(({ status: code, doc }) => {
    if (code !== 200) { status(doc.error, true); return; }
    const ov = new Image();
    ov.onload = () => { S.overview = ov; S.ready = true; draw(); };
    ov.src = withToken("api/overview");
    resize();
    start(doc, true);
    fit();
    status(`${doc.points.length} points · click to add, drag to move, ? for keys`);
  });

  // For tests and the curious: the state, the view, and whether all is settled.
  window.pick = {
    S, imageAt, screenAt, fit, select,
    setView(zoom, u0, v0) { S.view = { zoom, u0, v0 }; draw(); },
    idle() {
      return Boolean(S.ready) && !S.syncing && S.answered === S.edits && !S.previewBusy &&
        S.missing === 0 && !S.loupeMissing && !drawPending;
    },
  };
})();

// bvcnav replay page: plain JavaScript on a 2-D canvas, no dependencies, no network.
// The data (positions, per-step status, cells of the stored steps, chart series) is the
// JSON in <script id="bvc-data">, arrays little-endian base64 (bvcnav.viz.replay).
// The state the tests read is exposed as window.bvcReplay.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("bvc-data").textContent);
  const meta = D.meta;
  const N = meta.n;
  const T = meta.steps;
  const dt = meta.dt;
  // rows are recorded steps: every step, or every K-th (meta.row_steps, record_every K > 1)
  const rowSteps = meta.row_steps;
  const stepOf = (k) => (rowSteps ? rowSteps[k] : k);
  const rowDt = rowSteps && rowSteps.length > 1 ? (dt * rowSteps[rowSteps.length - 1]) / (rowSteps.length - 1) : dt;

  function decode(text, Type) {
    const bin = atob(text);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  const P = decode(D.positions, Float32Array); // (T+1) * N * 2
  const S = decode(D.status, Uint8Array); // (T+1) * N
  const R = decode(D.radius, Float32Array);
  const H = D.headings ? decode(D.headings, Float32Array) : null; // (T+1) * N rad, differential drive
  const goals = decode(D.goals, Float32Array);
  const starts = decode(D.starts, Float32Array);
  const finalStatus = decode(D.final_status, Uint8Array);
  const cellSteps = D.cells.steps;
  const cellCounts = decode(D.cells.counts, Uint16Array); // cellSteps.length * N
  const cellVerts = decode(D.cells.vertices, Float32Array);
  const cellTargets = decode(D.cells.targets, Float32Array);
  const arrived = decode(D.chart.arrived, Int32Array);
  const minDist = decode(D.chart.min_distance, Float32Array);
  // cellStart[s * N + i]: first vertex of robot i's cell at stored step s
  const cellStart = new Uint32Array(cellCounts.length + 1);
  for (let j = 0; j < cellCounts.length; j++) cellStart[j + 1] = cellStart[j] + cellCounts[j];

  const STATUS_NAMES = ["moving", "stuck", "arrived", "absent"];
  const STATUS_COLORS = ["#3b7dd8", "#e8590c", "#2f9e44", "#999999"];
  const CELL_FILLS = ["rgba(59,125,216,0.13)", "rgba(232,89,12,0.20)", "rgba(47,158,68,0.13)", "rgba(0,0,0,0)"];
  const FINAL_NAMES = ["reached", "deadlock", "timeout", "removed"];

  const $ = (id) => document.getElementById(id);
  const canvas = $("view"); // front: moving things
  const ctx = canvas.getContext("2d");
  const back = $("back"); // back: scene and cells
  const backCtx = back.getContext("2d");
  const chart = $("chart");
  const chartCtx = chart.getContext("2d");
  const slider = $("slider");
  const playButton = $("play");
  const speedSelect = $("speed");
  const trailSelect = $("trail");
  const layerIds = ["cells", "paths", "targets", "goals", "center", "regions", "obstacles", "starts"];
  const layers = {};

  const state = {
    step: 0,
    playing: false,
    cursor: 0, // fractional step while playing
    scale: 1, // CSS pixels per metre
    cx: 0, // world point at the canvas centre, m
    cy: 0,
    selected: -1,
    hover: -1,
  };
  const perf = { draw: [], interval: [], back: [] }; // ms: every frame, between frames, back canvas
  let width = 1;
  let height = 1;
  let dpr = 1;

  // ------------------------------------------------------------------ helpers

  function px(k, i) {
    return P[(k * N + i) * 2];
  }
  function py(k, i) {
    return P[(k * N + i) * 2 + 1];
  }
  function fmt(x, d) {
    return Number.isFinite(x) ? x.toFixed(d) : "-";
  }
  function cellIndex(k) {
    // the last stored cell step <= k (binary search)
    let lo = 0;
    let hi = cellSteps.length - 1;
    while (lo < hi) {
      const mid = (lo + hi + 1) >> 1;
      if (cellSteps[mid] <= k) lo = mid;
      else hi = mid - 1;
    }
    return lo;
  }
  function worldToScreen(x, y) {
    return [(x - state.cx) * state.scale + width / 2, height / 2 - (y - state.cy) * state.scale];
  }
  function screenToWorld(sx, sy) {
    return [(sx - width / 2) / state.scale + state.cx, (height / 2 - sy) / state.scale + state.cy];
  }
  function robotAt(sx, sy) {
    const [wx, wy] = screenToWorld(sx, sy);
    const k = state.step;
    let best = -1;
    let bestD = Infinity;
    for (let i = 0; i < N; i++) {
      const dx = px(k, i) - wx;
      const dy = py(k, i) - wy;
      const d = dx * dx + dy * dy;
      const reach = Math.max(R[i], 5 / state.scale);
      if (d < bestD && d <= reach * reach) {
        best = i;
        bestD = d;
      }
    }
    return best;
  }
  function nearestNeighbour(k, i) {
    const x = px(k, i);
    const y = py(k, i);
    let best = -1;
    let bestD = Infinity;
    for (let j = 0; j < N; j++) {
      if (j === i || S[k * N + j] === 3) continue;
      const d = Math.hypot(px(k, j) - x, py(k, j) - y);
      if (d < bestD) {
        best = j;
        bestD = d;
      }
    }
    return [best, bestD];
  }

  // ------------------------------------------------------------------ drawing

  function pathPolygon(c, poly) {
    c.moveTo(poly[0][0], poly[0][1]);
    for (let v = 1; v < poly.length; v++) c.lineTo(poly[v][0], poly[v][1]);
    c.closePath();
  }

  function drawScene(c, unit) {
    const sc = D.scene;
    if (layers.regions && sc.regions.length) {
      c.fillStyle = "rgba(51,102,204,0.07)";
      c.strokeStyle = "rgba(26,51,128,0.8)";
      c.lineWidth = unit;
      for (const r of sc.regions) {
        c.beginPath();
        pathPolygon(c, r);
        c.fill();
        c.stroke();
      }
    }
    if (sc.workspace) {
      c.strokeStyle = "#000";
      c.lineWidth = 1.5 * unit;
      c.beginPath();
      pathPolygon(c, sc.workspace);
      c.stroke();
    }
    if (layers.center && sc.center) {
      c.beginPath();
      c.arc(sc.center.position[0], sc.center.position[1], sc.center.radius, 0, 2 * Math.PI);
      c.fillStyle = "rgba(128,128,128,0.12)";
      c.fill();
      c.setLineDash([6 * unit, 4 * unit]);
      c.strokeStyle = "#404040";
      c.lineWidth = 1.2 * unit;
      c.stroke();
      c.setLineDash([]);
    }
  }

  function drawObstacles(c, unit) {
    c.fillStyle = "#737373";
    c.strokeStyle = "#262626";
    c.lineWidth = unit;
    c.beginPath();
    for (const o of D.scene.obstacles) pathPolygon(c, o);
    c.fill();
    c.stroke();
  }

  // Two stacked canvases: the back one (white, scene, cells) changes only at stored cell steps
  // or when the view moves; the front one (paths, goals, targets, robots) every frame. The
  // browser composites them, so 1,000 translucent cells are rasterised once per stored step.
  let backKey = "";

  function drawBack(k) {
    const s = layers.cells ? cellIndex(k) : -1;
    const sc = D.scene;
    const key = [s, state.scale, state.cx, state.cy, width, height, dpr, layers.regions, layers.obstacles, layers.center].join();
    if (key === backKey) return s < 0 ? -1 : cellSteps[s];
    backKey = key;
    const t0 = performance.now();
    const c = backCtx;
    c.setTransform(1, 0, 0, 1, 0, 0);
    c.fillStyle = "#fff";
    c.fillRect(0, 0, back.width, back.height);
    worldTransform(c);
    const unit = 1 / state.scale;
    drawScene(c, unit);
    if (s < 0) {
      if (sc.obstacles.length && layers.obstacles) drawObstacles(c, unit);
      return -1;
    }
    const base = s * N;
    const at = cellSteps[s] * N; // coloured by the status at the cells' own step
    // One fill per cell (a convex polygon: the rasteriser's fast path; one path of 1,000
    // translucent cells is ten times slower to fill), then one stroke of all outlines.
    const outlines = new Path2D();
    for (let code = 0; code < 3; code++) {
      c.fillStyle = CELL_FILLS[code];
      for (let i = 0; i < N; i++) {
        const m = cellCounts[base + i];
        if (m < 3 || S[at + i] !== code) continue;
        const v0 = cellStart[base + i] * 2;
        const cell = new Path2D();
        cell.moveTo(cellVerts[v0], cellVerts[v0 + 1]);
        for (let v = 1; v < m; v++) cell.lineTo(cellVerts[v0 + 2 * v], cellVerts[v0 + 2 * v + 1]);
        cell.closePath();
        c.fill(cell);
        outlines.addPath(cell);
      }
    }
    c.strokeStyle = "rgba(40,40,60,0.55)";
    c.lineWidth = 0.7 * unit;
    c.stroke(outlines);
    if (sc.obstacles.length && layers.obstacles) drawObstacles(c, unit); // obstacles above the cells
    record(perf.back, performance.now() - t0);
    return cellSteps[s];
  }

  function worldTransform(c) {
    // world (m, y up) -> device pixels
    const s = state.scale;
    c.setTransform(dpr * s, 0, 0, -dpr * s, dpr * (width / 2 - state.cx * s), dpr * (height / 2 + state.cy * s));
  }

  function trailSteps() {
    const v = trailSelect.value;
    return v === "all" ? Infinity : parseInt(v, 10);
  }

  function drawPaths(k, unit) {
    const first = Math.max(0, k - trailSteps());
    const span = k - first;
    if (span < 1) return;
    // at most ~200 points per path: older parts are drawn at a coarser step
    const stride = Math.max(1, Math.ceil(span / 200));
    ctx.beginPath();
    for (let i = 0; i < N; i++) {
      let started = false;
      for (let t = first; t <= k; t += stride) {
        const x = px(t, i);
        if (Number.isNaN(x)) {
          started = false;
          continue;
        }
        if (started) ctx.lineTo(x, py(t, i));
        else ctx.moveTo(x, py(t, i));
        started = true;
      }
      if (started && !Number.isNaN(px(k, i))) ctx.lineTo(px(k, i), py(k, i));
    }
    ctx.strokeStyle = "rgba(60,70,110,0.45)";
    ctx.lineWidth = unit;
    ctx.stroke();
  }

  function drawCrosses(xy, size, color, unit) {
    ctx.beginPath();
    for (let i = 0; i < N; i++) {
      const x = xy[2 * i];
      const y = xy[2 * i + 1];
      if (!Number.isFinite(x)) continue;
      ctx.moveTo(x - size, y - size);
      ctx.lineTo(x + size, y + size);
      ctx.moveTo(x - size, y + size);
      ctx.lineTo(x + size, y - size);
    }
    ctx.strokeStyle = color;
    ctx.lineWidth = 1.2 * unit;
    ctx.stroke();
  }

  function drawTargets(k, unit) {
    const s = cellIndex(k);
    const base = s * N * 2;
    ctx.beginPath();
    for (let i = 0; i < N; i++) {
      const tx = cellTargets[base + 2 * i];
      if (!Number.isFinite(tx) || S[k * N + i] === 3) continue;
      ctx.moveTo(px(k, i), py(k, i));
      ctx.lineTo(tx, cellTargets[base + 2 * i + 1]);
    }
    ctx.strokeStyle = "rgba(200,0,120,0.5)";
    ctx.lineWidth = unit;
    ctx.stroke();
    drawCrosses(cellTargets.subarray(base, base + 2 * N), 3 * unit, "rgba(200,0,120,0.9)", unit);
  }

  function drawRobots(k, unit) {
    const minR = 1.5 * unit;
    for (let code = 0; code < 3; code++) {
      ctx.beginPath();
      for (let i = 0; i < N; i++) {
        if (S[k * N + i] !== code) continue;
        const x = px(k, i);
        const y = py(k, i);
        const r = Math.max(R[i], minR);
        ctx.moveTo(x + r, y);
        ctx.arc(x, y, r, 0, 2 * Math.PI);
      }
      ctx.fillStyle = STATUS_COLORS[code];
      ctx.fill();
      if (state.scale * R[0] > 3) {
        ctx.strokeStyle = "#111";
        ctx.lineWidth = 0.6 * unit;
        ctx.stroke();
      }
    }
    if (H) {  // heading ticks: centre to rim along the heading
      ctx.beginPath();
      for (let i = 0; i < N; i++) {
        if (S[k * N + i] === 3) continue;
        const x = px(k, i);
        const y = py(k, i);
        const r = Math.max(R[i], minR);
        const a = H[k * N + i];
        ctx.moveTo(x, y);
        ctx.lineTo(x + r * Math.cos(a), y + r * Math.sin(a));
      }
      ctx.strokeStyle = "#111";
      ctx.lineWidth = 1.2 * unit;
      ctx.stroke();
    }
  }

  function drawSelection(k, unit) {
    const i = state.selected;
    if (i < 0 || S[k * N + i] === 3) return;
    const x = px(k, i);
    const y = py(k, i);
    const s = cellIndex(k);
    const m = cellCounts[s * N + i];
    if (m >= 3) {
      const v0 = cellStart[s * N + i] * 2;
      ctx.beginPath();
      ctx.moveTo(cellVerts[v0], cellVerts[v0 + 1]);
      for (let v = 1; v < m; v++) ctx.lineTo(cellVerts[v0 + 2 * v], cellVerts[v0 + 2 * v + 1]);
      ctx.closePath();
      ctx.fillStyle = "rgba(255,200,0,0.35)";
      ctx.fill();
      ctx.strokeStyle = "#b07800";
      ctx.lineWidth = 1.5 * unit;
      ctx.stroke();
    }
    ctx.beginPath();
    ctx.moveTo(x, y);
    ctx.lineTo(goals[2 * i], goals[2 * i + 1]);
    ctx.setLineDash([4 * unit, 3 * unit]);
    ctx.strokeStyle = "#555";
    ctx.lineWidth = unit;
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.beginPath();
    ctx.arc(x, y, Math.max(R[i], 1.5 * unit) + 3 * unit, 0, 2 * Math.PI);
    ctx.strokeStyle = "#000";
    ctx.lineWidth = 2 * unit;
    ctx.stroke();
  }

  function draw() {
    const t0 = performance.now();
    const k = state.step;
    const cellStep = drawBack(k);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    worldTransform(ctx);
    const unit = 1 / state.scale; // one CSS pixel in metres
    if (layers.paths) drawPaths(k, unit);
    if (layers.starts) drawCrosses(starts, 2.5 * unit, "rgba(0,0,0,0.35)", unit);
    if (layers.goals) drawCrosses(goals, 3 * unit, "rgba(20,20,20,0.75)", unit);
    if (layers.targets) drawTargets(k, unit);
    drawRobots(k, unit);
    drawSelection(k, unit);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    const note = $("cellnote");
    if (cellStep < 0) note.textContent = "";
    else if (cellStep === k) note.textContent = `cells of step ${k}`;
    else note.textContent = `cells of step ${cellStep} (stored every ${D.cells.every} steps)`;
    updateText(k);
    drawChartCursor(k);
    record(perf.draw, performance.now() - t0);
  }

  function snapshot() {
    // both canvases as one PNG data URL (what the user sees in the drawing area)
    const c = document.createElement("canvas");
    c.width = canvas.width;
    c.height = canvas.height;
    const g = c.getContext("2d");
    g.drawImage(back, 0, 0);
    g.drawImage(canvas, 0, 0);
    return c.toDataURL("image/png");
  }

  function record(list, value) {
    list.push(value);
    if (list.length > 5000) list.shift();
  }

  // ------------------------------------------------------------------ text panels

  function updateText(k) {
    slider.value = String(k);
    $("counter").textContent = `step ${stepOf(k)} / ${stepOf(T)} \u00b7 t = ${(stepOf(k) * dt).toFixed(1)} s`;
    const counts = [0, 0, 0, 0];
    for (let i = 0; i < N; i++) counts[S[k * N + i]]++;
    $("legend").innerHTML = [0, 1, 2]
      .map((c) => `<span class="sw" style="background:${STATUS_COLORS[c]}"></span>${STATUS_NAMES[c]} ${counts[c]}`)
      .join(" &nbsp; ");
    const info = $("info");
    const i = state.selected;
    if (i < 0) {
      info.textContent = "click a robot";
      return;
    }
    const code = S[k * N + i];
    const lines = [`robot ${i}`, `status      ${STATUS_NAMES[code]} (final: ${FINAL_NAMES[finalStatus[i]]})`];
    if (code !== 3) {
      const x = px(k, i);
      const y = py(k, i);
      const speed = k > 0 ? Math.hypot(x - px(k - 1, i), y - py(k - 1, i)) / ((stepOf(k) - stepOf(k - 1)) * dt) : 0;
      const [j, dnn] = nearestNeighbour(k, i);
      const s = cellIndex(k);
      const tx = cellTargets[(s * N + i) * 2];
      const ty = cellTargets[(s * N + i) * 2 + 1];
      lines.push(
        `position    (${fmt(x, 3)}, ${fmt(y, 3)}) m`,
        `speed       ${fmt(speed, 3)} m/s (max ${fmt(meta.max_speed, 2)})`,
        `nearest     ${fmt(dnn, 3)} m, robot ${j} (2 r_s = ${fmt(2 * meta.safety_radius, 3)})`,
        `to goal     ${fmt(Math.hypot(goals[2 * i] - x, goals[2 * i + 1] - y), 3)} m`,
        `target      (${fmt(tx, 3)}, ${fmt(ty, 3)}) m at step ${cellSteps[s]}`,
        `cell        ${cellCounts[s * N + i]} vertices at step ${cellSteps[s]}`
      );
    }
    info.textContent = "";
    const head = document.createElement("b");
    head.textContent = lines[0];
    info.appendChild(head);
    info.appendChild(document.createTextNode("\n" + lines.slice(1).join("\n")));
  }

  function writeMeta() {
    $("title").textContent = meta.name;
    const m = meta.metrics;
    const rows = [
      `controller  ${meta.controller}`,
      `robots      ${N}, ${stepOf(T)} steps of ${dt} s${rowSteps ? ` (${T + 1} recorded)` : ""}`,
      `r_s         ${meta.safety_radius} m, max speed ${meta.max_speed} m/s`,
      `min dist    ${fmt(m.min_distance, 4)} m, collisions ${m.collisions}`,
      `makespan    ${m.makespan_s === null || m.makespan_s === undefined ? "-" : fmt(m.makespan_s, 1) + " s"}`,
      `stuck from  ${meta.status_source}`,
      `cells       every ${D.cells.every} step(s), ${cellSteps.length} stored`,
    ];
    $("meta").textContent = rows.join("\n");
  }

  // ------------------------------------------------------------------ chart

  const chartBg = document.createElement("canvas");
  let chartMax = 1;

  function chartGeometry() {
    return { w: chart.clientWidth || 280, h: chart.clientHeight || 150, pad: 4 };
  }

  function drawChartBackground() {
    const { w, h, pad } = chartGeometry();
    chart.width = chartBg.width = Math.round(w * dpr);
    chart.height = chartBg.height = Math.round(h * dpr);
    const c = chartBg.getContext("2d");
    c.setTransform(dpr, 0, 0, dpr, 0, 0);
    c.fillStyle = "#fff";
    c.fillRect(0, 0, w, h);
    let top = 2 * meta.safety_radius;
    for (let k = 0; k <= T; k++) if (Number.isFinite(minDist[k]) && minDist[k] < 3.4e38) top = Math.max(top, minDist[k]);
    chartMax = top * 1.1;
    const X = (k) => pad + ((w - 2 * pad) * k) / Math.max(T, 1);
    const Yn = (v) => h - pad - ((h - 2 * pad) * v) / Math.max(N, 1);
    const Yd = (v) => h - pad - ((h - 2 * pad) * Math.min(v, chartMax)) / chartMax;
    c.setLineDash([4, 3]);
    c.strokeStyle = "#d33";
    c.beginPath();
    c.moveTo(pad, Yd(2 * meta.safety_radius));
    c.lineTo(w - pad, Yd(2 * meta.safety_radius));
    c.stroke();
    c.setLineDash([]);
    const stride = Math.max(1, Math.floor(T / (2 * w)));
    c.lineWidth = 1.5;
    c.strokeStyle = STATUS_COLORS[2];
    c.beginPath();
    for (let k = 0; k <= T; k += stride) c.lineTo(X(k), Yn(arrived[k]));
    c.stroke();
    c.strokeStyle = "#7b2cbf";
    c.beginPath();
    for (let k = 0; k <= T; k += stride) if (minDist[k] < 3.4e38) c.lineTo(X(k), Yd(minDist[k]));
    c.stroke();
    $("chartkey").innerHTML =
      `<span style="color:${STATUS_COLORS[2]}">&#9472; arrived (0-${N})</span> &nbsp; ` +
      `<span style="color:#7b2cbf">&#9472; min distance (0-${fmt(chartMax, 2)} m)</span> &nbsp; ` +
      `<span style="color:#d33">- - 2 r_s</span>`;
  }

  function drawChartCursor(k) {
    const { w, h, pad } = chartGeometry();
    chartCtx.setTransform(1, 0, 0, 1, 0, 0);
    chartCtx.drawImage(chartBg, 0, 0);
    chartCtx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const x = pad + ((w - 2 * pad) * k) / Math.max(T, 1);
    chartCtx.strokeStyle = "#000";
    chartCtx.lineWidth = 1;
    chartCtx.beginPath();
    chartCtx.moveTo(x, 0);
    chartCtx.lineTo(x, h);
    chartCtx.stroke();
    chartCtx.fillStyle = "#000";
    chartCtx.font = "11px system-ui, sans-serif";
    chartCtx.fillText(`${arrived[k]} arrived, d_min ${fmt(minDist[k], 3)} m`, pad + 2, 12);
  }

  // ------------------------------------------------------------------ control

  let frameRequested = false;
  let lastFrame = null;

  function requestDraw() {
    if (!frameRequested) {
      frameRequested = true;
      requestAnimationFrame(frame);
    }
  }

  function frame(now) {
    frameRequested = false;
    if (state.playing) {
      if (lastFrame !== null) {
        const elapsed = now - lastFrame;
        record(perf.interval, elapsed);
        state.cursor += (elapsed / 1000) * (parseFloat(speedSelect.value) / rowDt);
        if (state.cursor >= T) {
          state.cursor = T;
          setPlaying(false);
        }
        state.step = Math.floor(state.cursor);
      }
      lastFrame = now;
      if (state.playing) requestDraw();
    }
    draw();
  }

  function setStep(k) {
    const step = Math.max(0, Math.min(T, Math.round(Number(k)) || 0));
    state.step = step;
    state.cursor = step;
    requestDraw();
    return step;
  }

  function setPlaying(on) {
    if (on && state.step >= T) setStep(0);
    state.playing = on;
    lastFrame = null;
    playButton.textContent = on ? "pause" : "play";
    if (on) requestDraw();
  }

  function fit() {
    showBox(D.scene.view);
  }

  function showBox(v) {
    // v = [[xmin, ymin], [xmax, ymax]], m
    const w = Math.max(v[1][0] - v[0][0], 1e-9);
    const h = Math.max(v[1][1] - v[0][1], 1e-9);
    state.scale = 0.96 * Math.min(width / w, height / h);
    state.cx = (v[0][0] + v[1][0]) / 2;
    state.cy = (v[0][1] + v[1][1]) / 2;
    requestDraw();
  }

  function resize() {
    dpr = window.devicePixelRatio || 1;
    const first = width === 1;
    width = Math.max(1, canvas.clientWidth);
    height = Math.max(1, canvas.clientHeight);
    canvas.width = back.width = Math.round(width * dpr);
    canvas.height = back.height = Math.round(height * dpr);
    backKey = "";
    drawChartBackground();
    if (first) fit();
    requestDraw();
  }

  function select(i) {
    state.selected = i;
    requestDraw();
  }

  function setLayer(name, on) {
    layers[name] = Boolean(on);
    $("show-" + name).checked = layers[name];
    requestDraw();
  }

  function setupControls() {
    slider.max = String(T);
    slider.addEventListener("input", () => setStep(slider.value));
    playButton.addEventListener("click", () => setPlaying(!state.playing));
    const speeds = [0.25, 0.5, 1, 2, 5, 10, 20, 50, 100, 200];
    const wanted = (T * rowDt) / 20; // the whole run in about 20 s
    let best = speeds[0];
    for (const v of speeds) if (Math.abs(Math.log(v / wanted)) < Math.abs(Math.log(best / wanted))) best = v;
    for (const v of speeds) {
      const o = document.createElement("option");
      o.value = String(v);
      o.textContent = `${v}x`;
      if (v === best) o.selected = true;
      speedSelect.appendChild(o);
    }
    speedSelect.dataset.default = String(best);
    const tenSeconds = Math.max(1, Math.round(10 / rowDt));
    trailSelect.options[0].value = String(tenSeconds);
    trailSelect.options[1].value = String(6 * tenSeconds);
    trailSelect.value = N <= 30 ? "all" : String(tenSeconds);
    trailSelect.addEventListener("change", requestDraw);
    for (const name of layerIds) {
      const box = $("show-" + name);
      layers[name] = box.checked;
      box.addEventListener("change", () => setLayer(name, box.checked));
    }
    if (!D.scene.center) $("show-center").disabled = true;
    if (!D.scene.regions.length) $("show-regions").disabled = true;
    if (!D.scene.obstacles.length) $("show-obstacles").disabled = true;
    $("fit").addEventListener("click", fit);

    let drag = null;
    canvas.addEventListener("mousedown", (e) => {
      drag = { x: e.clientX, y: e.clientY, cx: state.cx, cy: state.cy, moved: false };
    });
    window.addEventListener("mousemove", (e) => {
      const rect = canvas.getBoundingClientRect();
      if (drag) {
        const dx = e.clientX - drag.x;
        const dy = e.clientY - drag.y;
        if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
        if (drag.moved) {
          canvas.classList.add("dragging");
          state.cx = drag.cx - dx / state.scale;
          state.cy = drag.cy + dy / state.scale;
          requestDraw();
        }
        return;
      }
      if (e.target !== canvas) return;
      const i = robotAt(e.clientX - rect.left, e.clientY - rect.top);
      const tip = $("tip");
      if (i >= 0) {
        tip.style.display = "block";
        tip.style.left = `${e.clientX - rect.left + 12}px`;
        tip.style.top = `${e.clientY - rect.top + 12}px`;
        tip.textContent = `robot ${i} \u00b7 ${STATUS_NAMES[S[state.step * N + i]]}`;
      } else tip.style.display = "none";
      state.hover = i;
    });
    window.addEventListener("mouseup", (e) => {
      if (drag && !drag.moved && e.target === canvas) {
        const rect = canvas.getBoundingClientRect();
        select(robotAt(e.clientX - rect.left, e.clientY - rect.top));
      }
      drag = null;
      canvas.classList.remove("dragging");
    });
    canvas.addEventListener(
      "wheel",
      (e) => {
        e.preventDefault();
        const rect = canvas.getBoundingClientRect();
        const sx = e.clientX - rect.left;
        const sy = e.clientY - rect.top;
        const [wx, wy] = screenToWorld(sx, sy);
        state.scale *= Math.exp(-e.deltaY * 0.0015);
        // keep the point under the cursor fixed
        state.cx = wx - (sx - width / 2) / state.scale;
        state.cy = wy + (sy - height / 2) / state.scale;
        requestDraw();
      },
      { passive: false }
    );
    let seeking = false;
    const seek = (e) => {
      const { w, pad } = chartGeometry();
      const rect = chart.getBoundingClientRect();
      setStep(((e.clientX - rect.left - pad) / (w - 2 * pad)) * T);
    };
    chart.addEventListener("mousedown", (e) => {
      seeking = true;
      seek(e);
    });
    chart.addEventListener("mousemove", (e) => seeking && seek(e));
    window.addEventListener("mouseup", () => (seeking = false));
    document.addEventListener("keydown", (e) => {
      if (e.target instanceof HTMLSelectElement) return;
      const big = e.shiftKey ? 10 : 1;
      if (e.key === " ") setPlaying(!state.playing);
      else if (e.key === "ArrowRight") setStep(state.step + big);
      else if (e.key === "ArrowLeft") setStep(state.step - big);
      else if (e.key === "Home") setStep(0);
      else if (e.key === "End") setStep(T);
      else if (e.key === "f") fit();
      else return;
      e.preventDefault();
    });
    new ResizeObserver(resize).observe($("stage"));
  }

  window.bvcReplay = {
    n: N,
    steps: T,
    hasHeadings: Boolean(H),
    heading: (k, i) => (H ? H[k * N + i] : null),
    meta: meta,
    cellSteps: cellSteps,
    get step() {
      return state.step;
    },
    get playing() {
      return state.playing;
    },
    get selected() {
      return state.selected;
    },
    layers: layers,
    perf: perf,
    setStep: setStep,
    setPlaying: setPlaying,
    setLayer: setLayer,
    select: select,
    fit: fit,
    showBox: showBox,
    // positions (x0, y0, x1, y1, ...) of every robot at step k (default: the shown step), m
    positionsAt: (k) => Array.from(P.subarray((k ?? state.step) * N * 2, ((k ?? state.step) + 1) * N * 2)),
    statusAt: (k) => Array.from(S.subarray((k ?? state.step) * N, ((k ?? state.step) + 1) * N)),
    worldToScreen: worldToScreen,
    drawNow: draw,
    snapshot: snapshot,
  };

  writeMeta();
  setupControls();
  resize();
})();

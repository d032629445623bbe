// gcs-planner live map: draws /api/scene once and every /api/events state on a canvas (README, "Live web map").
"use strict";

(function () {
  const GROUP_COLOURS = ["#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"];
  const VEHICLE_COLOURS = ["#d62728", "#ff7f0e", "#1565c0", "#6a1b9a", "#00838f", "#558b2f", "#ad1457", "#4e342e"];
  const SHARED_COLOUR = "#37474f";

  // the token: from the page's own address (?token=... or #token=...), sent with every API request
  const query = new URLSearchParams(location.search);
  const hash = new URLSearchParams(location.hash.replace(/^#/, ""));
  const token = query.get("token") || hash.get("token") || "";

  const map = document.getElementById("map");
  const ctx = map.getContext("2d");
  const chart = document.getElementById("chart");
  const $ = (id) => document.getElementById(id);

  const app = { scene: null, state: null, view: null, connection: "connecting", drawn: {}, updates: 0, tiles: {} };
  window.gcsMap = app; // for the browser test and the curious

  function api(path, options) {
    const opts = Object.assign({ headers: {} }, options || {});
    if (token) opts.headers["Authorization"] = "Bearer " + token;
    return fetch(path, opts);
  }

  function colourOfGroup(index, group) {
    if (group === -2) return SHARED_COLOUR;
    if (index === undefined || index === null || index < 0) return "#555";
    return GROUP_COLOURS[index % GROUP_COLOURS.length];
  }

  function vehicleColour(sysid) {
    const ids = (app.state ? app.state.vehicles : []).map((v) => v.sysid).sort((a, b) => a - b);
    const i = Math.max(0, ids.indexOf(sysid));
    return VEHICLE_COLOURS[i % VEHICLE_COLOURS.length];
  }

  // ---------------------------------------------------------------- geodesy (local tangent plane)
  // WGS84 radii of curvature at the origin: latitude and longitude of an ENU offset, flat-earth
  // (README: within a metre over the first few kilometres from the origin)
  const A = 6378137.0, E2 = 6.69437999014e-3;
  function radii() {
    const phi = (app.scene.origin.lat_deg * Math.PI) / 180;
    const s = Math.sin(phi);
    const w = Math.sqrt(1 - E2 * s * s);
    return { M: (A * (1 - E2)) / (w * w * w), N: A / w, cos: Math.cos(phi) }; // meridian, prime vertical (m)
  }
  function enuToLatLon(e, n) {
    const o = app.scene.origin, r = radii();
    return [o.lat_deg + (n / r.M) * (180 / Math.PI), o.lon_deg + (e / (r.N * r.cos)) * (180 / Math.PI)];
  }
  function latLonToEnu(lat, lon) {
    const o = app.scene.origin, r = radii();
    return [((lon - o.lon_deg) * Math.PI / 180) * r.N * r.cos, ((lat - o.lat_deg) * Math.PI / 180) * r.M];
  }

  // ---------------------------------------------------------------- view: metres <-> pixels
  function fitView() {
    // the area, the buildings and (once there is a state) the circles and the aircraft
    const a = app.scene.area;
    let x0 = a.x_min_m, x1 = a.x_max_m, y0 = a.y_min_m, y1 = a.y_max_m;
    const add = (x, y) => { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); };
    for (const b of app.scene.buildings) for (const p of b.footprint_m) add(p[0], p[1]);
    if (app.state) {
      for (const c of app.state.circles) {
        add(c.center_m[0] - c.radius_m, c.center_m[1] - c.radius_m);
        add(c.center_m[0] + c.radius_m, c.center_m[1] + c.radius_m);
      }
      for (const v of app.state.vehicles) if (v.position_m) add(v.position_m[0], v.position_m[1]);
    }
    const pad = 0.06 * Math.max(x1 - x0, y1 - y0, 100);
    const w = map.clientWidth || 800, h = map.clientHeight || 600;
    const scale = Math.min(w / (x1 - x0 + 2 * pad), h / (y1 - y0 + 2 * pad));
    app.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale: scale };
  }
  function toPx(p) {
    const v = app.view;
    return [map.clientWidth / 2 + (p[0] - v.cx) * v.scale, map.clientHeight / 2 - (p[1] - v.cy) * v.scale];
  }
  function toM(x, y) {
    const v = app.view;
    return [v.cx + (x - map.clientWidth / 2) / v.scale, v.cy - (y - map.clientHeight / 2) / v.scale];
  }

  // ---------------------------------------------------------------- drawing
  function path(points, close) {
    ctx.beginPath();
    points.forEach((p, i) => {
      if (p[0] === null || p[1] === null) return;
      const q = toPx(p);
      if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
    });
    if (close) ctx.closePath();
  }

  function drawTiles() {
    const url = app.scene.tile_url;
    if (!url) return;
    // web-mercator tiles at a zoom that gives about one tile pixel per screen pixel
    const mPerPx = 1 / app.view.scale;
    const lat0 = app.scene.origin.lat_deg;
    const z = Math.max(0, Math.min(19, Math.round(Math.log2((156543.03 * Math.cos(lat0 * Math.PI / 180)) / mPerPx))));
    const tileOf = (lat, lon) => {
      const n = Math.pow(2, z);
      const x = ((lon + 180) / 360) * n;
      const r = (lat * Math.PI) / 180;
      const y = ((1 - Math.log(Math.tan(r) + 1 / Math.cos(r)) / Math.PI) / 2) * n;
      return [x, y];
    };
    const lonOf = (x) => (x / Math.pow(2, z)) * 360 - 180;
    const latOf = (y) => (Math.atan(Math.sinh(Math.PI * (1 - (2 * y) / Math.pow(2, z)))) * 180) / Math.PI;
    const c0 = toM(0, map.clientHeight), c1 = toM(map.clientWidth, 0);
    const sw = enuToLatLon(c0[0], c0[1]), ne = enuToLatLon(c1[0], c1[1]);
    const t0 = tileOf(ne[0], sw[1]), t1 = tileOf(sw[0], ne[1]);
    for (let tx = Math.floor(t0[0]); tx <= Math.floor(t1[0]); tx++) {
      for (let ty = Math.floor(t0[1]); ty <= Math.floor(t1[1]); ty++) {
        const src = url.replace("{z}", z).replace("{x}", tx).replace("{y}", ty);
        let img = app.tiles[src];
        if (!img) { img = new Image(); img.onload = draw; img.src = src; app.tiles[src] = img; }
        if (!img.complete || !img.naturalWidth) continue;
        const a = toPx(latLonToEnu(latOf(ty), lonOf(tx))), b = toPx(latLonToEnu(latOf(ty + 1), lonOf(tx + 1)));
        ctx.drawImage(img, a[0], a[1], b[0] - a[0], b[1] - a[1]);
      }
    }
  }

  function drawScene() {
    const s = app.scene;
    const top = Math.max(s.max_height_m, 1);
    for (const b of s.buildings) {
      const f = Math.min(1, Math.max(0, b.height_m / top));
      const g = Math.round(215 - 120 * f);
      ctx.fillStyle = `rgb(${g},${g},${g})`;
      ctx.strokeStyle = "#555";
      ctx.lineWidth = 0.6;
      path(b.footprint_m, true);
      ctx.fill();
      ctx.stroke();
    }
    const a = s.area;
    ctx.setLineDash([2, 3]);
    ctx.strokeStyle = "#000";
    ctx.lineWidth = 1;
    path([[a.x_min_m, a.y_min_m], [a.x_max_m, a.y_min_m], [a.x_max_m, a.y_max_m], [a.x_min_m, a.y_max_m]], true);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  function drawCircle(c, colour, width, dash) {
    const p = toPx(c.center_m);
    const r = c.radius_m * app.view.scale;
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.setLineDash(dash);
    ctx.beginPath();
    ctx.arc(p[0], p[1], r, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.setLineDash([]);
    // direction arrows at the four compass points: counter-clockwise or clockwise as seen from above
    const sign = c.direction === "cw" ? -1 : 1;
    ctx.fillStyle = colour;
    for (let k = 0; k < 4; k++) {
      const t = (k * Math.PI) / 2 + Math.PI / 4;
      const x = p[0] + r * Math.cos(t), y = p[1] - r * Math.sin(t);
      const dx = -Math.sin(t) * sign, dy = -Math.cos(t) * sign; // screen-space tangent
      const L = 13;
      ctx.beginPath();
      ctx.moveTo(x + dx * L, y + dy * L);
      ctx.lineTo(x - dx * L * 0.4 + dy * L * 0.6, y - dy * L * 0.4 - dx * L * 0.6);
      ctx.lineTo(x - dx * L * 0.4 - dy * L * 0.6, y - dy * L * 0.4 + dx * L * 0.6);
      ctx.closePath();
      ctx.lineWidth = 1.5;
      ctx.strokeStyle = "#fff";
      ctx.stroke();
      ctx.fill();
    }
    ctx.beginPath();
    ctx.moveTo(p[0] - 4, p[1]); ctx.lineTo(p[0] + 4, p[1]); ctx.moveTo(p[0], p[1] - 4); ctx.lineTo(p[0], p[1] + 4);
    ctx.lineWidth = 1;
    ctx.strokeStyle = colour;
    ctx.stroke();
  }

  function drawState() {
    const st = app.state;
    const colourOf = {};
    for (const g of st.groups) colourOf[g.id] = g.colour;
    app.drawn = { circles: 0, vehicles: 0, tracks: 0, groups: 0 };
    // circles
    for (const c of st.circles) {
      const col = colourOfGroup(c.colour, c.group);
      drawCircle(c, col, 2, [7, 5]);
      const p = toPx(c.center_m);
      ctx.fillStyle = col;
      ctx.font = "11px sans-serif";
      ctx.fillText(`${c.group === -2 ? "shared" : "g" + c.group} ${Math.round(c.altitude_m)} m ${c.direction}`,
        p[0] + 6, p[1] - 6);
      app.drawn.circles++;
    }
    // tracks: uncertainty, then the dots
    for (const t of st.tracks) {
      const col = t.excluded ? "#999" : colourOfGroup(colourOf[t.group], t.group);
      const p = toPx(t.position_m);
      const e = t.ellipse_m;
      if (e && e[0] !== null && e[0] * app.view.scale > 2) {
        ctx.save();
        ctx.translate(p[0], p[1]);
        ctx.rotate(-e[2]);
        ctx.beginPath();
        ctx.ellipse(0, 0, Math.max(e[0] * app.view.scale, 1), Math.max(e[1] * app.view.scale, 1), 0, 0, 2 * Math.PI);
        ctx.globalAlpha = 0.12;
        ctx.fillStyle = col;
        ctx.fill();
        ctx.globalAlpha = 0.45;
        ctx.strokeStyle = col;
        ctx.lineWidth = 1;
        ctx.stroke();
        ctx.restore();
        ctx.globalAlpha = 1;
      }
      ctx.beginPath();
      ctx.arc(p[0], p[1], 3.5, 0, 2 * Math.PI);
      if (t.state === "coasting") {
        ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.stroke();
      } else {
        ctx.fillStyle = col; ctx.fill();
      }
      if (t.excluded) {
        ctx.strokeStyle = "#555"; ctx.lineWidth = 1;
        ctx.beginPath(); ctx.moveTo(p[0] - 5, p[1] - 5); ctx.lineTo(p[0] + 5, p[1] + 5);
        ctx.moveTo(p[0] + 5, p[1] - 5); ctx.lineTo(p[0] - 5, p[1] + 5); ctx.stroke();
      }
      if (app.selectedTrack === t.id) {
        ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.arc(p[0], p[1], 7, 0, 2 * Math.PI); ctx.stroke();
      }
      app.drawn.tracks++;
    }
    // group centroids
    for (const g of st.groups) {
      const p = toPx(g.centroid_m);
      ctx.strokeStyle = colourOfGroup(g.colour, g.id);
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(p[0] - 5, p[1] - 5); ctx.lineTo(p[0] + 5, p[1] + 5);
      ctx.moveTo(p[0] + 5, p[1] - 5); ctx.lineTo(p[0] - 5, p[1] + 5);
      ctx.stroke();
      app.drawn.groups++;
    }
    // aircraft: camera footprint, transition, trail, the aircraft
    const where = {};
    for (const v of st.vehicles) {
      const col = vehicleColour(v.sysid);
      if (v.camera_footprint_m && v.camera_footprint_m.length > 2) {
        path(v.camera_footprint_m, true);
        ctx.fillStyle = col; ctx.globalAlpha = 0.05; ctx.fill();
        ctx.globalAlpha = 0.35; ctx.strokeStyle = col; ctx.lineWidth = 1; ctx.stroke();
        ctx.globalAlpha = 1;
      }
      if (v.transition_m && v.transition_m.length > 1 && v.control !== "operator") {
        path(v.transition_m, false);
        ctx.setLineDash([2, 4]); ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.stroke(); ctx.setLineDash([]);
      }
      if (v.trail_m && v.trail_m.length > 1) {
        path(v.trail_m, false);
        ctx.strokeStyle = col; ctx.globalAlpha = 0.55; ctx.lineWidth = 3; ctx.stroke(); ctx.globalAlpha = 1;
      }
    }
    for (const v of st.vehicles) {
      if (!v.position_m) continue;
      const col = vehicleColour(v.sysid);
      const p = toPx(v.position_m);
      where[v.sysid] = p;
      const a = v.course_rad || 0;
      ctx.save();
      ctx.translate(p[0], p[1]);
      ctx.rotate(-a);
      ctx.beginPath();
      ctx.moveTo(12, 0); ctx.lineTo(-8, 7); ctx.lineTo(-4, 0); ctx.lineTo(-8, -7); ctx.closePath();
      ctx.fillStyle = v.lost ? "#9e9e9e" : col;
      ctx.fill();
      ctx.strokeStyle = "#000"; ctx.lineWidth = 0.8; ctx.stroke();
      ctx.restore();
      if (v.control === "operator") {
        ctx.strokeStyle = "#ff6d00"; ctx.lineWidth = 2.5;
        ctx.beginPath(); ctx.arc(p[0], p[1], 16, 0, 2 * Math.PI); ctx.stroke();
      }
      ctx.font = "bold 11px sans-serif";
      const label = `sys ${v.sysid} ${v.mode} ${v.alt_m === null ? "" : Math.round(v.alt_m) + " m"}` +
        (v.control === "operator" ? " OPERATOR" : "") + (v.lost ? " LOST" : "");
      ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255,255,255,0.85)"; ctx.strokeText(label, p[0] + 14, p[1] + 4);
      ctx.fillStyle = v.control === "operator" ? "#e65100" : "#111"; ctx.fillText(label, p[0] + 14, p[1] + 4);
      app.drawn.vehicles++;
    }
    // separation warnings: a red line between the pair
    for (const w of st.separation_warnings) {
      const m = /sys (\d+) and sys (\d+)/.exec(w);
      if (!m || !where[m[1]] || !where[m[2]]) continue;
      const p = where[m[1]], q = where[m[2]];
      ctx.strokeStyle = "#c62828"; ctx.lineWidth = 3;
      ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
    }
  }

  function niceLength(m) {
    const e = Math.pow(10, Math.floor(Math.log10(m)));
    for (const k of [5, 2, 1]) if (k * e <= m) return k * e;
    return e;
  }

  function drawFurniture() {
    const h = map.clientHeight, w = map.clientWidth;
    // scale bar, bottom right
    const len = niceLength(150 / app.view.scale);
    const px = len * app.view.scale;
    const x0 = w - px - 20, y0 = h - 22;
    ctx.fillStyle = "rgba(255,255,255,0.85)";
    ctx.fillRect(x0 - 8, y0 - 18, px + 16, 28);
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x0, y0 - 5); ctx.lineTo(x0, y0); ctx.lineTo(x0 + px, y0); ctx.lineTo(x0 + px, y0 - 5); ctx.stroke();
    ctx.fillStyle = "#000"; ctx.font = "11px sans-serif"; ctx.textAlign = "center";
    ctx.fillText(len >= 1000 ? `${len / 1000} km` : `${len} m`, x0 + px / 2, y0 - 7);
    // north arrow, top left (ENU: north is up)
    const nx = 28, ny = 22;
    ctx.beginPath(); ctx.moveTo(nx, ny); ctx.lineTo(nx + 8, ny + 24); ctx.lineTo(nx, ny + 18); ctx.lineTo(nx - 8, ny + 24);
    ctx.closePath(); ctx.fillStyle = "#222"; ctx.fill();
    ctx.font = "bold 12px sans-serif"; ctx.fillText("N", nx, ny + 38);
    ctx.textAlign = "start";
  }

  function draw() {
    const dpr = window.devicePixelRatio || 1;
    const w = map.clientWidth, h = map.clientHeight;
    if (map.width !== Math.round(w * dpr) || map.height !== Math.round(h * dpr)) {
      map.width = Math.round(w * dpr); map.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    if (!app.scene) return;
    if (!app.view) fitView();
    drawTiles();
    drawScene();
    if (app.state) drawState();
    drawFurniture();
  }

  // ---------------------------------------------------------------- the side panel
  function text(el, value) { if (el.textContent !== value) el.textContent = value; }

  function fmtTime(t) {
    if (t === null || t === undefined) return "-";
    const s = Math.max(0, Math.floor(t));
    return `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
  }

  function renderPanel() {
    const st = app.state;
    text($("plan-number"), String(st.plan));
    text($("sim-time"), fmtTime(st.time_s));
    $("paused").hidden = !st.paused;
    text($("vehicle-count"), `(${st.vehicles.length})`);
    const box = $("vehicles");
    box.textContent = "";
    for (const v of st.vehicles) {
      const div = document.createElement("div");
      div.className = "vehicle";
      div.dataset.sysid = v.sysid;
      div.style.borderLeftColor = vehicleColour(v.sysid);
      const pos = v.position_m ? `E ${Math.round(v.position_m[0])} N ${Math.round(v.position_m[1])} m, alt ${Math.round(v.alt_m)} m` : "no position";
      const circle = v.circle ? `circle (${Math.round(v.circle.center_m[0])}, ${Math.round(v.circle.center_m[1])}) r ${Math.round(v.circle.radius_m)} m ${v.circle.direction}` : "no circle of ours";
      const upload = v.last_upload || "-";
      div.innerHTML =
        `<div class="head">sys ${v.sysid} <span class="mode">${esc(v.mode)}</span> ${v.armed ? "armed" : "disarmed"}` +
        (v.lost ? ' <span class="lost">LOST</span>' : "") + ` <small>${esc(v.flavour)}</small></div>` +
        `<div>${pos}${v.heading_deg === null ? "" : `, course ${Math.round(v.heading_deg)}&deg;`}</div>` +
        `<div>group ${groupName(v.group)}; ${circle}</div>` +
        `<div class="${upload.startsWith("failed") ? "fail" : ""}">upload: <span class="upload">${esc(upload)}</span></div>` +
        `<div>control: <span class="control ${v.control === "operator" ? "op" : ""}">${esc(v.control)}</span>` +
        (v.control_note ? ` <small>(${esc(v.control_note)})</small>` : "") + "</div>" +
        (v.position_note ? `<div class="fail">${esc(v.position_note)}</div>` : "");
      if (app.scene.control) {
        const b = document.createElement("button");
        b.type = "button";
        const release = v.control === "operator";
        b.textContent = release ? "release to the planner" : "set aside (operator)";
        b.onclick = () => control({ action: release ? "release" : "set_aside", sysid: v.sysid });
        div.appendChild(b);
      }
      box.appendChild(div);
    }
    const fmtF = (f) => (f === null || f === undefined ? "-" : `${(100 * f).toFixed(0)}%`);
    $("plan-summary").innerHTML =
      `layout ${esc(st.layout || "-")}; <span id="circle-count">${st.circles.length}</span> circle(s), ` +
      `${st.groups.length} group(s), ${st.tracks.length} track(s)` +
      (st.excluded_tracks.length ? `, excluded: ${st.excluded_tracks.join(", ")}` : "") +
      `<br>visible now: ${fmtF(st.visible.now)}` + (app.scene.control ? "<br><small>click a track to exclude or include it</small>" : "");
    text($("visible-kind"), st.visible.kind === "ground_truth" ? "(ground truth)" : "(the plan's predicted F)");
    const list = (id, items) => {
      const ul = $(id);
      ul.textContent = "";
      for (const w of items) { const li = document.createElement("li"); li.textContent = w; ul.appendChild(li); }
    };
    list("separation", st.separation_warnings);
    list("warnings", st.warnings.length || st.separation_warnings.length ? st.warnings : ["none"]);
    renderTrackBox();
    drawChart();
  }

  function groupName(g) {
    return g === null || g === undefined ? "-" : g === -2 ? "shared" : g === -1 ? "idle" : String(g);
  }

  function esc(s) {
    return String(s === null || s === undefined ? "" : s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  }

  function drawChart() {
    const c = chart.getContext("2d");
    const dpr = window.devicePixelRatio || 1;
    const w = chart.clientWidth || 300, h = chart.clientHeight || 110;
    chart.width = Math.round(w * dpr); chart.height = Math.round(h * dpr);
    c.setTransform(dpr, 0, 0, dpr, 0, 0);
    c.clearRect(0, 0, w, h);
    const pts = app.state.visible.history.filter((p) => p[0] !== null);
    const L = 30, B = 16, T = 6;
    c.strokeStyle = "#ccc"; c.fillStyle = "#666"; c.font = "10px sans-serif"; c.lineWidth = 1;
    for (const f of [0, 0.5, 1]) {
      const y = T + (h - T - B) * (1 - f);
      c.beginPath(); c.moveTo(L, y); c.lineTo(w - 4, y); c.stroke();
      c.fillText(`${f * 100}%`, 2, y + 3);
    }
    if (pts.length < 2) { c.fillText("no history yet", L + 10, h / 2); return; }
    const t0 = pts[0][0], t1 = Math.max(pts[pts.length - 1][0], t0 + 1);
    c.fillText(fmtTime(t0), L, h - 3);
    c.textAlign = "right"; c.fillText(fmtTime(t1), w - 4, h - 3); c.textAlign = "start";
    c.strokeStyle = "#1f77b4"; c.lineWidth = 1.5;
    c.beginPath();
    let pen = false;
    for (const p of pts) {
      if (p[1] === null) { pen = false; continue; }
      const x = L + ((p[0] - t0) / (t1 - t0)) * (w - 4 - L), y = T + (h - T - B) * (1 - p[1]);
      if (pen) c.lineTo(x, y); else c.moveTo(x, y);
      pen = true;
    }
    c.stroke();
  }

  // ---------------------------------------------------------------- controls
  function showAnswer(message, ok) {
    const el = $("answer");
    el.hidden = false;
    el.textContent = message;
    el.className = "overlay" + (ok ? "" : " bad");
    clearTimeout(app.answerTimer);
    app.answerTimer = setTimeout(() => { el.hidden = true; }, 6000);
  }

  async function control(body) {
    try {
      const r = await api("/api/control", { method: "POST", body: JSON.stringify(body), headers: { "Content-Type": "application/json" } });
      const doc = await r.json().catch(() => ({ message: `HTTP ${r.status}` }));
      showAnswer(doc.message || `HTTP ${r.status}`, r.ok);
    } catch (err) {
      showAnswer(`the request failed: ${err}`, false);
    }
  }

  function renderTrackBox() {
    const box = $("track-box");
    const t = app.state && app.state.tracks.find((x) => x.id === app.selectedTrack);
    if (!t) { box.hidden = true; return; }
    box.hidden = false;
    const html = `track ${t.id}: ${t.state}, group ${groupName(t.group)}, &sigma; ${t.sigma_m} m` +
      `, ${Math.hypot(t.velocity_m_s[0], t.velocity_m_s[1]).toFixed(1)} m/s` + (t.excluded ? " (excluded)" : "");
    if (box.dataset.html !== html) {
      box.dataset.html = html;
      box.innerHTML = html;
      if (app.scene.control) {
        const b = document.createElement("button");
        b.type = "button";
        b.textContent = t.excluded ? "include in planning" : "exclude from planning";
        b.onclick = () => control({ action: t.excluded ? "include_track" : "exclude_track", track_id: t.id });
        box.appendChild(b);
      }
    }
  }

  // ---------------------------------------------------------------- interaction: cursor, pan, zoom, click
  let drag = null;
  map.addEventListener("mousemove", (ev) => {
    if (!app.scene || !app.view) return;
    const r = map.getBoundingClientRect();
    const x = ev.clientX - r.left, y = ev.clientY - r.top;
    if (drag) {
      app.view.cx = drag.cx - (x - drag.x) / app.view.scale;
      app.view.cy = drag.cy + (y - drag.y) / app.view.scale;
      drag.moved = drag.moved || Math.abs(x - drag.x) + Math.abs(y - drag.y) > 3;
      app.userMoved = app.userMoved || drag.moved;
      draw();
    }
    const m = toM(x, y);
    const ll = enuToLatLon(m[0], m[1]);
    text($("cursor"), `E ${m[0].toFixed(1)} m, N ${m[1].toFixed(1)} m   ${ll[0].toFixed(6)}, ${ll[1].toFixed(6)}`);
  });
  map.addEventListener("mousedown", (ev) => {
    if (!app.view) return;
    const r = map.getBoundingClientRect();
    drag = { x: ev.clientX - r.left, y: ev.clientY - r.top, cx: app.view.cx, cy: app.view.cy, moved: false };
  });
  window.addEventListener("mouseup", (ev) => {
    const d = drag;
    drag = null;
    if (!d || d.moved || !app.state) return;
    // a click: the nearest track within 10 px
    let best = null, bestD = 10;
    for (const t of app.state.tracks) {
      const p = toPx(t.position_m);
      const dist = Math.hypot(p[0] - d.x, p[1] - d.y);
      if (dist < bestD) { best = t; bestD = dist; }
    }
    app.selectedTrack = best ? best.id : null;
    renderTrackBox();
    draw();
  });
  map.addEventListener("wheel", (ev) => {
    if (!app.view) return;
    ev.preventDefault();
    app.userMoved = true;
    const r = map.getBoundingClientRect();
    const x = ev.clientX - r.left, y = ev.clientY - r.top;
    const before = toM(x, y);
    app.view.scale *= Math.exp(-ev.deltaY * 0.0015);
    const after = toM(x, y);
    app.view.cx += before[0] - after[0];
    app.view.cy += before[1] - after[1];
    draw();
  }, { passive: false });
  map.addEventListener("dblclick", () => { fitView(); draw(); });
  window.addEventListener("resize", draw);

  // ---------------------------------------------------------------- connection
  function setConnection(kind, label) {
    app.connection = kind;
    const el = $("connection");
    el.className = "conn conn-" + kind;
    text(el, label || kind);
  }

  function onState(doc) {
    app.state = doc;
    app.updates++;
    if (!app.userMoved && !app.fitted && doc.circles.length) { app.fitted = true; fitView(); }
    renderPanel();
    draw();
  }

  function connect() {
    const es = new EventSource("/api/events" + (token ? "?token=" + encodeURIComponent(token) : ""));
    es.addEventListener("open", () => setConnection("live"));
    es.addEventListener("state", (ev) => { setConnection("live"); onState(JSON.parse(ev.data)); });
    es.addEventListener("error", () => {
      if (es.readyState === EventSource.CLOSED) {
        setConnection("reconnecting", "reconnecting");
        setTimeout(connect, 2000);
      } else {
        setConnection("reconnecting", "reconnecting");
      }
    });
  }

  async function start() {
    try {
      const r = await api("/api/scene");
      if (r.status === 401) { setConnection("error", "no valid token: open the address printed with ?token=..."); return; }
      if (!r.ok) throw new Error(`HTTP ${r.status}`);
      app.scene = await r.json();
    } catch (err) {
      setConnection("reconnecting", "reconnecting");
      setTimeout(start, 2000);
      return;
    }
    text($("scene-name"), app.scene.name);
    $("controls-bar").hidden = !app.scene.control;
    text($("mode-note"), app.scene.control ? "controls on" : "read-only");
    $("btn-pause").onclick = () => control({ action: "pause" });
    $("btn-resume").onclick = () => control({ action: "resume" });
    draw();
    try {
      const r = await api("/api/state");
      if (r.ok) onState(await r.json());
    } catch (err) { /* the stream brings it */ }
    connect();
  }

  start();
})();

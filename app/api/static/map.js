// Airspace map: plain SVG, no tiles, no libraries. Reads only this service's endpoints.
// Coordinates: WGS84 lon/lat from the API, drawn in an equirectangular plane in metres around the
// airspace centre (x east, y south for SVG). Times: POSIX seconds (ms only at the Date boundary).
"use strict";

(() => {
  const SVG_NS = "http://www.w3.org/2000/svg";
  const M_PER_DEG = 111320;
  const TOKEN_KEY = "uam.token";
  const PAGE = 1000;

  const $ = (id) => document.getElementById(id);
  const state = {
    airspace: null, constraints: [], operations: [], volumes: [],
    opsById: new Map(), lon0: 0, lat0: 0, kx: 1, view: null, t: 0, tMin: 0, tMax: 1,
    playing: null, selected: null, follow: false,
  };
  const IN_FLIGHT = new Set(["Activated", "Nonconforming", "Contingent"]);
  const nowS = () => Date.now() / 1000;
  window.uamMap = state; // for debugging and the end-to-end test

  // ------------------------------------------------------------------ token and fetch

  function takeTokenFromFragment() {
    const params = new URLSearchParams(location.hash.replace(/^#/, ""));
    const token = params.get("token");
    if (token) {
      localStorage.setItem(TOKEN_KEY, token);
      params.delete("token");
      const rest = params.toString();
      history.replaceState(null, "", location.pathname + location.search + (rest ? "#" + rest : ""));
    }
  }

  class ApiError extends Error {
    constructor(status, detail) { super(detail); this.status = status; }
  }

  async function api(path) {
    const headers = { Accept: "application/json, application/geo+json" };
    const token = localStorage.getItem(TOKEN_KEY);
    if (token) headers.Authorization = "Bearer " + token;
    const res = await fetch(path, { headers });
    if (!res.ok) {
      let detail = res.statusText;
      try { const p = await res.json(); detail = p.detail || p.title || detail; } catch (e) { /* not JSON */ }
      throw new ApiError(res.status, detail);
    }
    return res.json();
  }

  function setStatus(text, kind) {
    const el = $("status");
    el.textContent = text;
    el.dataset.state = kind;
  }

  // ------------------------------------------------------------------ geometry

  function project(lon, lat) {
    return [(lon - state.lon0) * M_PER_DEG * state.kx, -(lat - state.lat0) * M_PER_DEG];
  }

  function ringPath(ring) {
    return ring.map(([lon, lat], i) => {
      const [x, y] = project(lon, lat);
      return (i ? "L" : "M") + x.toFixed(1) + " " + y.toFixed(1);
    }).join("") + "Z";
  }

  function geomPath(g) {
    if (!g) return "";
    if (g.type === "Polygon") return g.coordinates.map(ringPath).join("");
    if (g.type === "MultiPolygon") return g.coordinates.map((p) => p.map(ringPath).join("")).join("");
    return "";
  }

  function linePath(coords) {
    return coords.map(([lon, lat], i) => {
      const [x, y] = project(lon, lat);
      return (i ? "L" : "M") + x.toFixed(1) + " " + y.toFixed(1);
    }).join("");
  }

  function el(tag, attrs, parent) {
    const node = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    if (parent) parent.appendChild(node);
    return node;
  }

  const parseT = (s) => (s ? Date.parse(s) / 1000 : NaN);
  const fmtT = (t) => (Number.isFinite(t) ? new Date(t * 1000).toISOString().replace(".000Z", "Z") : "-");

  // ------------------------------------------------------------------ loading

  async function loadAll() {
    setStatus("loading...", "loading");
    try {
      state.airspace = await api("/airspace");
    } catch (e) {
      if (e.status === 409 || e.status === 404) { setStatus("no airspace loaded (PUT /airspace)", "error"); return; }
      if (e.status === 401 || e.status === 403) { setStatus("the API needs a token: click Token", "error"); return; }
      setStatus("cannot read /airspace: " + e.message, "error");
      return;
    }
    try {
      const [constraints, operations] = await Promise.all([api("/constraints"), loadOperations()]);
      state.constraints = constraints.features || [];
      state.operations = operations;
      state.opsById = new Map(operations.map((o) => [o.id, o]));
      const bbox = airspaceBbox(0.05);
      const vols = await api("/volumes?limit=10000&bbox=" + bbox.join(","));
      state.volumes = vols.features || [];
    } catch (e) {
      if (e.status === 401 || e.status === 403) { setStatus("the API needs a token: click Token", "error"); return; }
      setStatus("cannot load operations: " + e.message, "error");
      return;
    }
    draw();
    setStatus(
      `${state.operations.length} operations, ${state.volumes.length} volumes, ` +
      `${state.constraints.length} constraints`, "ready");
  }

  async function loadOperations() {
    const out = [];
    for (let offset = 0; offset < 50 * PAGE; offset += PAGE) {
      const page = await api(`/operations?limit=${PAGE}&offset=${offset}`);
      out.push(...page.operations);
      if (page.operations.length < PAGE) break;
    }
    return out;
  }

  function airspaceBbox(padFrac) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    const visit = (c) => {
      if (typeof c[0] === "number") {
        x0 = Math.min(x0, c[0]); x1 = Math.max(x1, c[0]); y0 = Math.min(y0, c[1]); y1 = Math.max(y1, c[1]);
      } else c.forEach(visit);
    };
    for (const f of state.airspace.features || []) if (f.geometry) visit(f.geometry.coordinates);
    const px = (x1 - x0) * padFrac, py = (y1 - y0) * padFrac;
    return [x0 - px, y0 - py, x1 + px, y1 + py].map((v) => +v.toFixed(6));
  }

  // ------------------------------------------------------------------ drawing

  function draw() {
    const [x0, y0, x1, y1] = airspaceBbox(0);
    state.lon0 = (x0 + x1) / 2; state.lat0 = (y0 + y1) / 2;
    state.kx = Math.cos(state.lat0 * Math.PI / 180);
    const [ax, ay] = project(x0, y1), [bx, by] = project(x1, y0);
    const pad = 0.04 * Math.max(bx - ax, by - ay);
    state.view = [ax - pad, ay - pad, bx - ax + 2 * pad, by - ay + 2 * pad];
    $("title").textContent = "Airspace map: " + (state.airspace.name || "airspace");
    for (const id of ["layer-bounds", "layer-nfz", "layer-constraints", "layer-routes", "layer-ovs",
      "layer-aircraft", "layer-live", "layer-vertiports"]) $(id).replaceChildren();
    drawAirspace();
    drawConstraints();
    drawOperations();
    drawVolumes();
    setupTime();
    applyView();
  }

  function drawAirspace() {
    for (const f of state.airspace.features || []) {
      const p = f.properties || {};
      if (p.kind === "operational_bounds") {
        el("path", { d: geomPath(f.geometry), class: "bounds", "data-kind": "bounds" }, $("layer-bounds"));
      } else if (p.kind === "nfz") {
        const node = el("path", { d: geomPath(f.geometry), class: "nfz", "data-id": p.id ?? "" }, $("layer-nfz"));
        node.addEventListener("click", (ev) => { ev.stopPropagation(); showDetails("NFZ", p); });
      } else if (p.kind === "vertiport") {
        const [x, y] = project(...f.geometry.coordinates);
        const g = el("g", { class: "vertiport", "data-id": String(p.id) }, $("layer-vertiports"));
        el("circle", { cx: x, cy: y, r: 1 }, g);
        const label = el("text", { x: x, y: y }, g);
        label.textContent = `${p.id} ${p.name || ""}`;
        g.addEventListener("click", (ev) => {
          ev.stopPropagation();
          showVertiport(p, f.geometry.coordinates);
        });
      }
    }
  }

  function drawConstraints() {
    for (const f of state.constraints) {
      const p = f.properties || {};
      const node = el("path", {
        d: geomPath(f.geometry), class: "constraint", "data-id": f.id,
        "data-t0": parseT(p.time_start), "data-t1": parseT(p.time_end),
      }, $("layer-constraints"));
      node.addEventListener("click", (ev) => { ev.stopPropagation(); showDetails("Constraint", { id: f.id, ...p }); });
    }
  }

  function drawOperations() {
    for (const op of state.operations) {
      if (!op.route || !op.route.coordinates || op.route.coordinates.length < 2) continue;
      const node = el("path", {
        d: linePath(op.route.coordinates), class: "route st-" + op.state, "data-op": op.id, "data-state": op.state,
      }, $("layer-routes"));
      node.addEventListener("click", (ev) => { ev.stopPropagation(); selectOperation(op.id); });
      if (op.etas && op.etas.length >= 2) {
        op._track = op.etas.map((e) => [parseT(e.eta), ...project(e.lon, e.lat)]);
        el("circle", { class: "aircraft st-" + op.state, "data-op": op.id, r: 1, cx: 0, cy: 0, "data-visible": "false" },
          $("layer-aircraft"));
      }
    }
  }

  function drawVolumes() {
    for (const f of state.volumes) {
      const p = f.properties || {};
      const op = state.opsById.get(p.operation_id);
      const st = op ? op.state : (p.kind === "contract" ? "Accepted" : "Planned");
      const node = el("path", {
        d: geomPath(f.geometry), class: "ov st-" + st, "data-op": p.operation_id, "data-kind": p.kind,
        "data-ordinal": p.ordinal, "data-t0": parseT(p.time_start), "data-t1": parseT(p.time_end),
        "data-visible": "false",
      }, $("layer-ovs"));
      node.addEventListener("click", (ev) => {
        ev.stopPropagation();
        selectOperation(p.operation_id, { volume: { id: f.id, ...p } });
      });
    }
  }

  // ------------------------------------------------------------------ time

  function setupTime() {
    let lo = Infinity, hi = -Infinity;
    for (const f of state.volumes) {
      lo = Math.min(lo, parseT(f.properties.time_start)); hi = Math.max(hi, parseT(f.properties.time_end));
    }
    for (const op of state.operations) {
      if (op.state !== "Planned" && op.state !== "Accepted") continue; // the slider spans live operations
      const d = parseT(op.departure), a = parseT(op.arrival);
      if (Number.isFinite(d)) lo = Math.min(lo, d);
      if (Number.isFinite(a)) hi = Math.max(hi, a);
    }
    if (!Number.isFinite(lo)) { lo = nowS(); hi = lo + 3600; }
    // a flight is live: the slider opens at now (inside its range) and follows it until moved
    const live = state.operations.some((op) => IN_FLIGHT.has(op.state));
    if (live) { lo = Math.min(lo, nowS()); hi = Math.max(hi, nowS() + 60); }
    state.tMin = Math.floor(lo); state.tMax = Math.ceil(Math.max(hi, lo + 1));
    const slider = $("slider");
    slider.min = 0; slider.max = state.tMax - state.tMin;
    const fromHash = parseT(new URLSearchParams(location.hash.replace(/^#/, "")).get("t"));
    state.follow = live && !Number.isFinite(fromHash);
    const t = Number.isFinite(fromHash) ? fromHash : (state.follow ? nowS() : state.tMin);
    slider.value = Math.round(Math.min(Math.max(t, state.tMin), state.tMax) - state.tMin);
    setTime(state.tMin + Number(slider.value));
  }

  function setTime(t) {
    state.t = t;
    let shown = 0;
    for (const node of $("layer-ovs").children) {
      const vis = +node.dataset.t0 <= t && t < +node.dataset.t1;
      node.dataset.visible = vis ? "true" : "false";
      if (vis) shown++;
    }
    for (const node of $("layer-constraints").children) {
      node.dataset.active = (+node.dataset.t0 <= t && t < +node.dataset.t1) ? "true" : "false";
    }
    let flying = 0;
    for (const node of $("layer-aircraft").children) {
      const op = state.opsById.get(node.dataset.op);
      const pos = op && op.state !== "Rejected" && op.state !== "Cancelled" ? positionAt(op._track, t) : null;
      node.dataset.visible = pos ? "true" : "false";
      if (pos) { node.setAttribute("cx", pos[0]); node.setAttribute("cy", pos[1]); flying++; }
    }
    $("time-label").textContent = `${fmtT(t)}  (+${Math.round(t - state.tMin)} s)`;
    $("map").dataset.time = String(t);
    $("map").dataset.follow = String(state.follow);
    $("map").dataset.visibleVolumes = String(shown);
    updateCounts(shown, flying);
  }

  function positionAt(track, t) {
    if (!track || t < track[0][0] || t > track[track.length - 1][0]) return null;
    for (let i = 1; i < track.length; i++) {
      const [ta, xa, ya] = track[i - 1], [tb, xb, yb] = track[i];
      if (t <= tb) {
        const u = tb > ta ? (t - ta) / (tb - ta) : 0;
        return [xa + u * (xb - xa), ya + u * (yb - ya)];
      }
    }
    return null;
  }

  function updateCounts(shown, flying) {
    const byState = {};
    for (const op of state.operations) byState[op.state] = (byState[op.state] || 0) + 1;
    const rows = Object.entries(byState).sort().map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
    $("counts").innerHTML = `<h3>Counts</h3><table>${rows}
      <tr><td>volumes at t</td><td id="count-visible">${shown}</td></tr>
      <tr><td>aircraft at t</td><td id="count-flying">${flying}</td></tr></table>`;
  }

  // following now: once a second the slider moves to now (its range grows with it)
  function followNow() {
    if (!state.follow || !state.view) return;
    const t = nowS();
    if (t > state.tMax) { state.tMax = Math.ceil(t + 60); $("slider").max = state.tMax - state.tMin; }
    $("slider").value = Math.round(t - state.tMin);
    setTime(t);
  }

  function startFollowing() {
    if (!state.view) return;
    state.follow = true;
    if (nowS() < state.tMin) { state.tMin = Math.floor(nowS()); $("slider").max = state.tMax - state.tMin; }
    followNow();
  }

  function stopFollowing() { state.follow = false; }

  function togglePlay() {
    if (state.playing) { clearInterval(state.playing); state.playing = null; $("play").innerHTML = "&#9654;"; return; }
    $("play").innerHTML = "&#10074;&#10074;";
    state.playing = setInterval(() => {
      const s = $("slider");
      const next = Number(s.value) + 5;
      s.value = next > Number(s.max) ? 0 : next;
      setTime(state.tMin + Number(s.value));
    }, 50);
  }

  function jump(dir) {
    // to the previous / next time at which a volume starts (volumes may be days apart)
    const starts = [...new Set(state.volumes.map((f) => Math.round(parseT(f.properties.time_start))))].sort((a, b) => a - b);
    const t = state.t;
    const target = dir > 0 ? starts.find((s) => s > t + 0.5) : starts.reverse().find((s) => s < t - 0.5);
    if (target === undefined) return;
    $("slider").value = target - state.tMin;
    setTime(target);
  }

  // ------------------------------------------------------------------ selection and details

  function escapeHtml(v) {
    return String(v).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
  }

  function showDetails(title, obj, extraHtml) {
    const rows = Object.entries(obj)
      .filter(([, v]) => v !== null && v !== undefined && typeof v !== "object")
      .map(([k, v]) => `<tr><td>${escapeHtml(k)}</td><td>${escapeHtml(v)}</td></tr>`).join("");
    $("details").innerHTML = `<h3>${escapeHtml(title)}</h3><table>${rows}</table>${extraHtml || ""}`;
  }

  // A vertiport's popup: its pads, how many are busy at the slider's time, and the booked take-off and
  // landing slots over the slider's span (GET /vertiports/{id}/slots; others' slots are anonymous).
  async function showVertiport(p, coords) {
    const info = { id: p.id, name: p.name, lon: coords[0], lat: coords[1], pads: p.pads ?? 1 };
    showDetails("Vertiport", info, "<p>loading pad slots...</p>");
    try {
      const q = `time_start=${encodeURIComponent(fmtT(state.tMin))}&time_end=${encodeURIComponent(fmtT(state.tMax + 3600))}`;
      const r = await api(`/vertiports/${encodeURIComponent(String(p.id))}/slots?${q}`);
      const busy = r.slots.filter((s) => parseT(s.time_start) <= state.t && state.t < parseT(s.time_end));
      const rows = r.slots.map((s) => `<tr class="pad-slot"><td>${escapeHtml(s.pad)}</td><td>${escapeHtml(s.movement)}</td>` +
        `<td>${escapeHtml(fmtT(parseT(s.time_start)))}</td><td>${escapeHtml(fmtT(parseT(s.time_end)))}</td>` +
        `<td>${escapeHtml(s.operation_id ? s.operation_id.slice(0, 8) : "busy")}</td></tr>`).join("");
      showDetails("Vertiport", {
        ...info, pads: r.pads, "movement (s)": r.movement_s,
        "pads busy now": `${new Set(busy.map((s) => s.pad)).size} of ${r.pads}`, "slots booked": r.slots.length,
      }, `<table class="pad-slots"><tr><th>pad</th><th>movement</th><th>from</th><th>to</th><th>operation</th></tr>${rows}</table>`);
    } catch (e) {
      showDetails("Vertiport", info, `<p>pad slots unavailable: ${escapeHtml(e.message)}</p>`);
    }
  }

  async function selectOperation(id, extra) {
    for (const n of document.querySelectorAll(".selected")) n.classList.remove("selected");
    for (const n of document.querySelectorAll(`[data-op="${CSS.escape(id)}"]`)) n.classList.add("selected");
    state.selected = id;
    const op = state.opsById.get(id);
    if (!op) { showDetails("Volume", (extra && extra.volume) || { operation_id: id }); return; }
    const info = {
      id: op.id, state: op.state, owner: op.owner, priority: op.priority,
      origin: op.origin.vertiport ?? `${op.origin.lon.toFixed(5)}, ${op.origin.lat.toFixed(5)}`,
      destination: op.destination.vertiport ?? `${op.destination.lon.toFixed(5)}, ${op.destination.lat.toFixed(5)}`,
      departure: op.departure, arrival: op.arrival,
      "length (km)": op.length_m ? (op.length_m / 1000).toFixed(3) : null,
      "cruise (m/s)": op.cruise_speed_mps, altitudes: `${op.altitude_lower_m}-${op.altitude_upper_m} m`,
      replans: op.replans, rejection: op.rejection_reason, ovn: op.ovn,
    };
    let html = "";
    if (extra && extra.volume) {
      const v = extra.volume;
      html += `<h3>Volume ${escapeHtml(v.ordinal)} (${escapeHtml(v.kind)})</h3><table>
        <tr><td>from</td><td>${escapeHtml(v.time_start)}</td></tr><tr><td>to</td><td>${escapeHtml(v.time_end)}</td></tr>
        <tr><td>altitudes</td><td>${escapeHtml(v.altitude_lower_m)}-${escapeHtml(v.altitude_upper_m)} m</td></tr></table>`;
    }
    if (extra && extra.live) {
      const f = extra.live;
      html += `<h3>Last report</h3><table><tr><td>time</td><td>${escapeHtml(f.time)}</td></tr>
        <tr><td>position</td><td>${escapeHtml(f.lon.toFixed(6))}, ${escapeHtml(f.lat.toFixed(6))}</td></tr>
        <tr><td>altitude</td><td>${escapeHtml(f.altitude_m.toFixed(1))} m</td></tr>
        <tr><td>state</td><td>${escapeHtml(f.state)}</td></tr>
        <tr><td>why</td><td>${escapeHtml(f.reason || "")}</td></tr></table>`;
    }
    showDetails("Operation", info, html + '<p class="hint" id="contract-info"></p>');
    if (op.state === "Accepted") {
      try {
        const c = await api(`/operations/${encodeURIComponent(id)}/contract`);
        const n = (c.features || []).length;
        const ell = (c.features || []).reduce((s, f) => s + ((f.properties.ellipses || []).length), 0);
        const node = $("contract-info");
        if (node && state.selected === id) {
          node.textContent = `contract: ${n} OVs, ${ell} ellipses, ${c.time_start} to ${c.time_end}`;
        }
      } catch (e) {
        const node = $("contract-info");
        if (node) node.textContent = "contract: " + e.message;
      }
    }
  }

  // ------------------------------------------------------------------ pan and zoom

  function applyView() {
    if (!state.view) return;
    const svg = $("map");
    svg.setAttribute("viewBox", state.view.join(" "));
    const px = svg.clientWidth || 800, py = svg.clientHeight || 600;
    const unit = Math.max(state.view[2] / px, state.view[3] / py); // metres per screen pixel
    for (const c of document.querySelectorAll(".vertiport circle")) c.setAttribute("r", 5 * unit);
    for (const t of document.querySelectorAll(".vertiport text")) {
      t.style.fontSize = 12 * unit + "px";
      t.style.strokeWidth = 3 * unit + "px";
      t.setAttribute("dx", 7 * unit);
      t.setAttribute("dy", 4 * unit);
    }
    for (const c of $("layer-aircraft").children) c.setAttribute("r", 4 * unit);
    for (const c of document.querySelectorAll(".live circle")) c.setAttribute("r", 6 * unit);
    for (const t of document.querySelectorAll(".live text")) {
      t.style.fontSize = 12 * unit + "px";
      t.style.strokeWidth = 3 * unit + "px";
      t.setAttribute("dx", 8 * unit);
      t.setAttribute("dy", -8 * unit);
    }
  }

  function setupPanZoom() {
    const svg = $("map");
    svg.addEventListener("wheel", (ev) => {
      if (!state.view) return;
      ev.preventDefault();
      const r = svg.getBoundingClientRect();
      const [vx, vy, vw, vh] = state.view;
      const scale = Math.max(vw / r.width, vh / r.height);
      const cx = vx + (ev.clientX - r.left - (r.width - vw / scale) / 2) * scale;
      const cy = vy + (ev.clientY - r.top - (r.height - vh / scale) / 2) * scale;
      const f = ev.deltaY > 0 ? 1.2 : 1 / 1.2;
      state.view = [cx - (cx - vx) * f, cy - (cy - vy) * f, vw * f, vh * f];
      applyView();
    }, { passive: false });
    let drag = null;
    svg.addEventListener("mousedown", (ev) => { drag = { x: ev.clientX, y: ev.clientY, view: state.view.slice() }; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", (ev) => {
      if (!drag || !state.view) return;
      const r = svg.getBoundingClientRect();
      const scale = Math.max(drag.view[2] / r.width, drag.view[3] / r.height);
      state.view = [drag.view[0] - (ev.clientX - drag.x) * scale, drag.view[1] - (ev.clientY - drag.y) * scale,
        drag.view[2], drag.view[3]];
      applyView();
    });
    window.addEventListener("resize", applyView);
  }

  // ------------------------------------------------------------------ start

  function setupControls() {
    $("slider").addEventListener("input", () => { stopFollowing(); setTime(state.tMin + Number($("slider").value)); });
    $("play").addEventListener("click", () => { stopFollowing(); togglePlay(); });
    $("prev").addEventListener("click", () => { stopFollowing(); jump(-1); });
    $("next").addEventListener("click", () => { stopFollowing(); jump(+1); });
    $("now").addEventListener("click", startFollowing);
    $("reload").addEventListener("click", loadAll);
    $("show-all-routes").addEventListener("change", (ev) => document.body.classList.toggle("hide-dead", !ev.target.checked));
    $("token-btn").addEventListener("click", () => {
      $("token-input").value = localStorage.getItem(TOKEN_KEY) || "";
      $("token-dialog").showModal();
    });
    $("token-dialog").addEventListener("close", () => {
      const v = $("token-dialog").returnValue;
      if (v === "save") localStorage.setItem(TOKEN_KEY, $("token-input").value.trim());
      if (v === "clear") localStorage.removeItem(TOKEN_KEY);
      if (v === "save" || v === "clear") loadAll();
    });
  }

  // ------------------------------------------------------------------ live flights

  // Operations in flight (Activated, Nonconforming, Contingent) at their newest reported position,
  // coloured by state, polled every LIVE_S seconds from GET /flights/live while the page is visible.
  const LIVE_S = 2;
  async function refreshLive() {
    if (document.hidden || !state.view) return;
    let live;
    try {
      live = await api("/flights/live");
    } catch (e) {
      return; // the static layers keep working without it
    }
    state.live = live.flights || [];
    const layer = $("layer-live");
    layer.replaceChildren();
    for (const f of state.live) {
      const op = state.opsById.get(f.operation_id);
      if (op && op.state !== f.state) op.state = f.state;
      if (f.lon == null || f.lat == null) continue;
      const [x, y] = project(f.lon, f.lat);
      const g = el("g", { class: "live st-" + f.state, "data-op": f.operation_id, "data-state": f.state }, layer);
      el("circle", { cx: x, cy: y, r: 1 }, g);
      const label = el("text", { x: x, y: y }, g);
      label.textContent = f.state === "Activated" ? "" : f.state;
      g.addEventListener("click", (ev) => { ev.stopPropagation(); selectOperation(f.operation_id, { live: f }); });
    }
    $("map").dataset.live = String(state.live.length);
    const counts = {};
    for (const f of state.live) counts[f.state] = (counts[f.state] || 0) + 1;
    $("live-counts").textContent = Object.entries(counts).map(([k, v]) => `${k} ${v}`).join(", ") || "none";
    applyView();
  }

  takeTokenFromFragment();
  setupControls();
  setupPanZoom();
  loadAll();
  setInterval(refreshLive, LIVE_S * 1000);
  setInterval(followNow, 1000);
})();

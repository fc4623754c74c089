// hiball live viewer: reads the WebSocket feed of `hiball serve` (messages documented in
// crates/hiball-server/src/feed.rs) and draws the room, the ceiling's LEDs coloured by
// autocalibration confidence, each HiBall's pose (axes) and trail, the LED flashing now with a
// line to the ball whose view reads it, and live error and noise plots. Plain canvas 2-D with
// its own perspective projection: no library, no build step.
//
// For tests the page exposes its state as `window.hiballState` and as data attributes of
// `#hiball-state` (data-connected, data-poses-drawn, data-frames-drawn, data-last-pose).
'use strict';
(function () {
  const BALL_COLOURS = ['#ffb347', '#6ec6ff', '#f78fb3', '#b8e986'];
  const TRAIL_SECONDS = 10;
  const PLOT_SECONDS = 10;

  const state = {
    connected: false,
    hello: null,
    messages: 0,
    posesReceived: 0,
    posesDrawn: 0,
    framesDrawn: 0,
    ledUpdates: 0,
    lastPose: null,
    balls: {},
    ended: null,
    errors: [],
  };
  window.hiballState = state;

  const stateEl = document.getElementById('hiball-state');
  const canvas = document.getElementById('scene');
  const ctx = canvas.getContext('2d');
  const connEl = document.getElementById('conn');

  // --- scene ---------------------------------------------------------------------------------
  let ledPos = new Float32Array(0);
  let ledConf = new Uint8Array(0);
  let room = { min_m: [0, 0, 0], max_m: [5, 5, 3], ceiling_height_m: 3 };
  const confColour = [];
  for (let c = 0; c <= 100; c++) {
    // dim red (0: the design position) -> amber (50) -> green (100: calibrated)
    const t = c / 100;
    const r = t < 0.5 ? 120 + (208 - 120) * (t / 0.5) : 208 - (208 - 48) * ((t - 0.5) / 0.5);
    const g = t < 0.5 ? 40 + (176 - 40) * (t / 0.5) : 176 + (192 - 176) * ((t - 0.5) / 0.5);
    const b = t < 0.5 ? 40 + (32 - 40) * (t / 0.5) : 32 + (96 - 32) * ((t - 0.5) / 0.5);
    confColour.push(`rgb(${r | 0},${g | 0},${b | 0})`);
  }

  // --- camera: orbit about the room's centre ------------------------------------------------
  const cam = { yaw: -2.2, pitch: 0.45, dist: 12, target: [0, 0, 1.5] };
  function resetCamera() {
    const [x0, y0] = room.min_m, [x1, y1, z1] = room.max_m;
    cam.target = [(x0 + x1) / 2, (y0 + y1) / 2, z1 / 2];
    cam.dist = 1.05 * Math.hypot(x1 - x0, y1 - y0, z1);
    cam.yaw = -2.2;
    cam.pitch = 0.45;
  }
  let basis = null;
  function updateBasis(w, h) {
    const cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch);
    const eye = [cam.target[0] + cam.dist * cp * Math.cos(cam.yaw), cam.target[1] + cam.dist * cp * Math.sin(cam.yaw), cam.target[2] + cam.dist * sp];
    const f = norm(sub(cam.target, eye));
    const r = norm(cross(f, [0, 0, 1]));
    const u = cross(r, f);
    basis = { eye, f, r, u, cx: w / 2, cy: h / 2, focal: 0.9 * Math.min(w, h) };
  }
  function project(x, y, z) {
    const b = basis;
    const dx = x - b.eye[0], dy = y - b.eye[1], dz = z - b.eye[2];
    const zc = dx * b.f[0] + dy * b.f[1] + dz * b.f[2];
    if (zc < 0.05) return null;
    const xc = dx * b.r[0] + dy * b.r[1] + dz * b.r[2];
    const yc = dx * b.u[0] + dy * b.u[1] + dz * b.u[2];
    return [b.cx + (b.focal * xc) / zc, b.cy - (b.focal * yc) / zc, zc];
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }
  function rotate(q, v) {
    // Hamilton quaternion (x, y, z, w) applied to v: v + 2w(q×v) + 2q×(q×v)
    const [x, y, z, w] = q;
    const t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])];
    return [v[0] + w * t[0] + (y * t[2] - z * t[1]), v[1] + w * t[1] + (z * t[0] - x * t[2]), v[2] + w * t[2] + (x * t[1] - y * t[0])];
  }

  let drag = null;
  canvas.addEventListener('mousedown', (e) => { drag = { x: e.clientX, y: e.clientY }; });
  window.addEventListener('mouseup', () => { drag = null; });
  window.addEventListener('mousemove', (e) => {
    if (!drag) return;
    cam.yaw -= (e.clientX - drag.x) * 0.008;
    cam.pitch = Math.max(-1.45, Math.min(1.45, cam.pitch + (e.clientY - drag.y) * 0.008));
    drag = { x: e.clientX, y: e.clientY };
  });
  canvas.addEventListener('wheel', (e) => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); }, { passive: false });
  canvas.addEventListener('dblclick', resetCamera);

  // --- the feed ------------------------------------------------------------------------------
  function ball(i) {
    if (!state.balls[i]) {
      state.balls[i] = { index: i, name: `ball${i}`, pose: null, trail: [], err: [], jitter: [], fstd: [], drawn: 0 };
    }
    return state.balls[i];
  }
  function onMessage(text) {
    let m;
    try { m = JSON.parse(text); } catch (e) { state.errors.push(String(e)); return; }
    state.messages++;
    if (m.type === 'hello') {
      state.hello = { ceiling: m.ceiling, leds: m.led_confidence.length, balls: m.balls, room: m.room, display_rate_hz: m.display_rate_hz };
      room = m.room;
      ledPos = Float32Array.from(m.led_position_m);
      ledConf = Uint8Array.from(m.led_confidence);
      for (const b of m.balls) ball(b.index).name = b.name;
      document.getElementById('truth-label').textContent = m.truth_label || '';
      // Error plots only where a truth exists (the simulator); a real device has none.
      document.getElementById('error-section').hidden = !m.simulation;
      resetCamera();
    } else if (m.type === 'leds') {
      if (m.confidence.length === ledConf.length) ledConf = Uint8Array.from(m.confidence);
      state.ledUpdates++;
      document.getElementById('leds-summary').textContent =
        `${m.refined} of ${m.confidence.length} LEDs refined; mean confidence ${m.mean_confidence.toFixed(1)} (t = ${m.t_s.toFixed(1)} s)`;
    } else if (m.type === 'pose') {
      state.posesReceived++;
      const b = ball(m.ball);
      b.name = m.name;
      b.pose = m;
      b.trail.push([m.t_s, m.position_m]);
      while (b.trail.length && b.trail[0][0] < m.t_s - TRAIL_SECONDS) b.trail.shift();
      if (m.truth) b.err.push([m.t_s, m.truth.error_mm]);
      // Noise: in simulation the 2 Hz high-passed error against the truth (no motion in it);
      // from real hardware the 2 Hz high-passed estimate itself (§6.1.2), which motion above
      // 2 Hz also feeds.
      b.noiseKind = m.truth ? 'vs truth' : 'jitter';
      b.jitter.push([m.t_s, m.truth ? m.truth.noise_mm : m.noise.jitter_mm]);
      b.fstd.push([m.t_s, m.noise.filter_std_mm]);
      for (const s of [b.err, b.jitter, b.fstd]) while (s.length && s[0][0] < m.t_s - PLOT_SECONDS) s.shift();
    } else if (m.type === 'end') {
      state.ended = m;
    }
  }
  let ws = null;
  function connect() {
    ws = new WebSocket(`ws://${location.host}/ws`);
    ws.onopen = () => { state.connected = true; };
    ws.onmessage = (e) => onMessage(e.data);
    ws.onclose = () => {
      state.connected = false;
      setTimeout(connect, 2000); // the server may come back
    };
    ws.onerror = () => {};
  }
  connect();

  // --- drawing -------------------------------------------------------------------------------
  function line(a, b) {
    if (!a || !b) return;
    ctx.beginPath();
    ctx.moveTo(a[0], a[1]);
    ctx.lineTo(b[0], b[1]);
    ctx.stroke();
  }
  function drawRoom() {
    const [x0, y0, z0] = room.min_m, [x1, y1, z1] = room.max_m;
    ctx.strokeStyle = '#2b3442';
    ctx.lineWidth = 1;
    for (let x = Math.ceil(x0); x <= x1; x++) line(project(x, y0, z0), project(x, y1, z0));
    for (let y = Math.ceil(y0); y <= y1; y++) line(project(x0, y, z0), project(x1, y, z0));
    ctx.strokeStyle = '#46536a';
    const c = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
    for (let i = 0; i < 4; i++) {
      const [ax, ay] = c[i], [bx, by] = c[(i + 1) % 4];
      line(project(ax, ay, z0), project(bx, by, z0));
      line(project(ax, ay, z1), project(bx, by, z1));
      line(project(ax, ay, z0), project(ax, ay, z1));
    }
  }
  function drawLeds() {
    const n = ledConf.length;
    for (let i = 0; i < n; i++) {
      const p = project(ledPos[3 * i], ledPos[3 * i + 1], ledPos[3 * i + 2]);
      if (!p) continue;
      ctx.fillStyle = confColour[ledConf[i]];
      ctx.fillRect(p[0] - 1.5, p[1] - 1.5, 3, 3);
    }
  }
  function drawBall(b, colour) {
    const m = b.pose;
    if (!m) return false;
    // trail
    ctx.strokeStyle = colour;
    ctx.globalAlpha = 0.6;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    let started = false;
    for (const [, p] of b.trail) {
      const s = project(p[0], p[1], p[2]);
      if (!s) { started = false; continue; }
      if (started) ctx.lineTo(s[0], s[1]); else ctx.moveTo(s[0], s[1]);
      started = true;
    }
    ctx.stroke();
    ctx.globalAlpha = 1;
    const p = m.position_m;
    const centre = project(p[0], p[1], p[2]);
    if (!centre) return false;
    // the LED flashing now and the line of sight of the view that reads it
    if (m.flash) {
      const l = project(m.flash.position_m[0], m.flash.position_m[1], m.flash.position_m[2]);
      if (l) {
        ctx.strokeStyle = m.kind === 'updated' ? '#fff7a8' : '#8a8a70';
        ctx.setLineDash([4, 3]);
        line(centre, l);
        ctx.setLineDash([]);
        ctx.fillStyle = '#ffffff';
        ctx.beginPath();
        ctx.arc(l[0], l[1], 5, 0, 2 * Math.PI);
        ctx.fill();
        ctx.fillStyle = '#fff7a8';
        ctx.fillText(`LED ${m.flash.id} · view ${m.flash.view}`, l[0] + 8, l[1] - 6);
      }
    }
    // pose axes: x red, y green, z blue (up through the top lens), 0.35 m
    const axes = [[[0.35, 0, 0], '#ff5050'], [[0, 0.35, 0], '#50e070'], [[0, 0, 0.35], '#5090ff']];
    ctx.lineWidth = 2.5;
    for (const [v, c] of axes) {
      const d = rotate(m.quat_xyzw, v);
      ctx.strokeStyle = m.locked ? c : '#777777';
      line(centre, project(p[0] + d[0], p[1] + d[1], p[2] + d[2]));
    }
    ctx.fillStyle = m.locked ? colour : '#777777';
    ctx.beginPath();
    ctx.arc(centre[0], centre[1], 5, 0, 2 * Math.PI);
    ctx.fill();
    ctx.fillText(`${b.name}${m.locked ? '' : ' (no lock)'}`, centre[0] + 8, centre[1] + 14);
    return true;
  }
  function drawPlot(id, series) {
    const c = document.getElementById(id);
    const w = c.clientWidth, h = c.clientHeight, dpr = window.devicePixelRatio || 1;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    let tmin = Infinity, tmax = -Infinity, ymax = 0;
    for (const s of series) for (const [t, y] of s.data) { tmin = Math.min(tmin, t); tmax = Math.max(tmax, t); ymax = Math.max(ymax, y); }
    g.font = '10px system-ui, sans-serif';
    g.fillStyle = '#8a94a6';
    if (!isFinite(tmax)) { g.fillText('waiting for data', 8, 16); return; }
    ymax = ymax > 0 ? ymax * 1.15 : 1;
    const L = 36, R = 6, T = 6, B = 16;
    const t0 = Math.max(tmin, tmax - PLOT_SECONDS); // fills from the left, then scrolls
    const X = (t) => L + ((t - t0) / PLOT_SECONDS) * (w - L - R);
    const Y = (y) => h - B - (y / ymax) * (h - T - B);
    g.strokeStyle = '#262d38';
    g.beginPath(); g.moveTo(L, T); g.lineTo(L, h - B); g.lineTo(w - R, h - B); g.stroke();
    g.fillText(ymax.toPrecision(2), 2, T + 8);
    g.fillText('0', 2, h - B);
    g.fillText(`t = ${t0.toFixed(0)} … ${(t0 + PLOT_SECONDS).toFixed(0)} s`, w - 90, h - 3);
    let lx = L + 4;
    for (const s of series) {
      g.strokeStyle = s.colour;
      g.setLineDash(s.dash || []);
      g.beginPath();
      s.data.forEach(([t, y], k) => (k ? g.lineTo(X(t), Y(y)) : g.moveTo(X(t), Y(y))));
      g.stroke();
      g.setLineDash([]);
      const last = s.data.length ? s.data[s.data.length - 1][1] : NaN;
      g.fillStyle = s.colour;
      const label = `${s.label} ${isFinite(last) ? last.toFixed(2) : '—'}`;
      g.fillText(label, lx, T + 10);
      lx += g.measureText(label).width + 10;
    }
  }
  function updateTable() {
    const body = document.querySelector('#balls tbody');
    const rows = Object.values(state.balls).map((b, k) => {
      const m = b.pose;
      const colour = BALL_COLOURS[b.index % BALL_COLOURS.length];
      if (!m) return `<tr><td><span class="swatch" style="background:${colour}"></span>${b.name}</td><td colspan="4">—</td></tr>`;
      const f = m.flash ? `${m.flash.id} · ${m.flash.view}` : '—';
      return `<tr><td><span class="swatch" style="background:${colour}"></span>${b.name}</td><td class="${m.locked ? 'ok' : 'bad'}">${m.locked ? 'yes' : 'no'}</td>` +
        `<td>${m.t_s.toFixed(2)}</td><td>${m.estimates}</td><td>${f}</td></tr>`;
    });
    body.innerHTML = rows.join('');
  }

  let lastTable = 0;
  function frame(now) {
    const w = canvas.clientWidth, h = canvas.clientHeight, dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = '#10141a';
    ctx.fillRect(0, 0, w, h);
    ctx.font = '12px system-ui, sans-serif';
    updateBasis(w, h);
    drawRoom();
    drawLeds();
    let latest = null;
    for (const b of Object.values(state.balls)) {
      if (drawBall(b, BALL_COLOURS[b.index % BALL_COLOURS.length])) {
        state.posesDrawn++;
        b.drawn++;
        if (!latest || b.pose.t_s > latest.t_s) latest = b.pose;
      }
    }
    if (latest) {
      const m = latest;
      state.lastPose = { ball: m.ball, t_s: m.t_s, position_m: m.position_m, quat_xyzw: m.quat_xyzw, locked: m.locked, sent: m.sent };
    }
    state.framesDrawn++;
    const balls = Object.values(state.balls);
    drawPlot('plot-error', balls.map((b) => ({ label: b.name, colour: BALL_COLOURS[b.index % 4], data: b.err })));
    drawPlot('plot-noise', balls.flatMap((b) => [
      { label: `${b.name} ${b.noiseKind || 'noise'}`, colour: BALL_COLOURS[b.index % 4], data: b.jitter },
      { label: 'σ', colour: BALL_COLOURS[b.index % 4], data: b.fstd, dash: [3, 3] },
    ]));
    if (now - lastTable > 200) { updateTable(); lastTable = now; }
    connEl.textContent = state.ended ? 'run ended' : state.connected ? 'live' : 'disconnected (retrying)';
    connEl.className = state.connected && !state.ended ? 'ok' : 'bad';
    stateEl.dataset.connected = String(state.connected);
    stateEl.dataset.posesDrawn = String(state.posesDrawn);
    stateEl.dataset.framesDrawn = String(state.framesDrawn);
    stateEl.dataset.lastPose = state.lastPose ? JSON.stringify(state.lastPose) : '';
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})();

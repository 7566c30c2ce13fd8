// viewer.js - the cuboid volume viewer: orbit camera, frame requests to
// /render, and a live timing panel. Plain JavaScript, no build step.
//
// Request policy: at most one /render request in flight. Camera changes
// while one is in flight only mark the view dirty; when the answer
// arrives the newest camera is requested, so a fast drag never queues a
// backlog of stale frames. While dragging (or orbiting) frames are
// JPEGs; once the camera rests, one full-size PNG follows.
//
// Adaptive quality: a drag frame's scale (and, below the smallest scale,
// its sample step) is picked from the round trips of the drag frames
// before it, so that they come at the target rate (20 frames/s unless
// the page says otherwise); the resting PNG is always full size.
//
// Window/level (right-drag, Shift+drag, Shift+arrows): the server's
// wl_level and wl_width, in the volume's 8-bit values, shown in the
// file's values through the histogram's source mapping.
//
// The view lives in the page's address (history.replaceState, no reload):
// volume, camera, transfer function (a preset's name or the editor's
// custom points), interpolation, blend, iso, shading, crop, projection
// and the traversal settings, so a copied link opens the same picture.
// The transfer-function editor is tf-editor.js.
'use strict';

(function () {
  const $ = (id) => document.getElementById(id);
  const view = $('view');
  const img = $('frame');
  const ui = {
    volume: $('volume'), tf: $('tf'), algo: $('algo'), interp: $('interp'),
    blend: $('blend'), compositing: $('compositing'), skip: $('skip'), shade: $('shade'), edges: $('edges'), iso: $('iso'), ortho: $('ortho'), orbit: $('orbit'),
    reset: $('reset'), skipped: $('t-skipped'),
    error: $('error'), hint: $('hint'), mode: $('mode'),
    queue: $('t-queue'), render: $('t-render'), encode: $('t-encode'),
    rtt: $('t-rtt'), fps: $('t-fps'), size: $('t-size'),
    spark: $('spark'), legend: $('legend'), info: $('info'), frames: $('frames'),
    crop: ['x0', 'x1', 'y0', 'y1', 'z0', 'z1'].map((k) => $('crop-' + k)),
    cropReset: $('crop-reset'),
    tfCanvas: $('tf-canvas'), tfName: $('tf-name'), tfAxis: $('tf-axis'), copy: $('copy-link'),
    fpsTarget: $('fps-target'), scale: $('t-scale'), download: $('download'),
    tfSave: $('tf-save'), tfLoad: $('tf-load'), tfFile: $('tf-file'),
    colorbar: $('colorbar'), wl: $('wl'), wlReset: $('wl-reset'),
  };
  // The transfer-function picker's entry for the editor's own curve.
  const CUSTOM = 'custom';
  let lastTf = null; // the picker's value before a change

  // zoom 1 is the server's fit distance: the bounding sphere fills the
  // shorter side, which leaves a cube's volume small; 1.2 lets it fill
  // the view from most directions.
  const HOME = { az: 30, el: 20, zoom: 1.2 };
  const ALGOS = ['cuboid', 'tiled', 'pixel'];
  const COLORS = { cuboid: '#5fb3ff', tiled: '#ffb454', pixel: '#c792ea' };
  const HISTORY = 100;
  const MAX_SIDE = 2048;
  const FOV = 30;
  const MIN_SCALE = 0.125; // of the view's size, for drag frames
  const MAX_STEP = 4;      // sample step for drag frames at MIN_SCALE
  const DOWNLOAD_SIDE = 4096; // the download's longer side, at most
  // wl_level and wl_width's ranges (src/params.c)
  const WL = { level: [-255, 510], width: [1, 1020] };

  const cam = { az: HOME.az, el: HOME.el, zoom: HOME.zoom };
  // Window/level in the volume's 8-bit values; width 0: none.
  const wl = { level: 127.5, width: 0 };
  const state = {
    inFlight: false,
    dirty: false,          // the camera or settings changed since the last request
    interactive: false,    // dragging or pinching
    orbiting: false,
    needFinal: false,      // a full-size PNG is owed once interaction stops
    shownUrl: null,
    frames: 0,
    kinds: { drag: 0, orbit: 0, final: 0 }, // frames shown, by kind
    doneTimes: [],         // completion times for frames/s
    history: { cuboid: [], tiled: [], pixel: [] },
    volumes: [],
    presets: {},           // preset name -> points [[v, r, g, b, a]] (GET /tf)
    ready: false,          // the link was read: from now on the view writes it
    adapt: { scale: 0.5, step: 1 }, // the next drag frame's scale and step
    dragLog: [],           // the last drag frames' {scale, step, rtt, target}
    source: null,          // the histogram's source mapping (or null)
    maxPixels: 4096 * 4096, // the server's --max-pixels (/volumes)
    tfAuto: true,          // the TF is the volume's own pick, not the user's
  };
  // For tests and the curious: the numbers behind the panel.
  // tfPoints(): the editor's curve, [[v, r, g, b, a]].
  window.cuboidViewer = { state, cam, wl, last: null, tfPoints: () => editor.points() };

  // ---- camera -> request ------------------------------------------------

  function fitDistance() {
    // Bounding-sphere radii at which the sphere fills the shorter side
    // (the server's dist=0 convention): 1 / sin(fov / 2).
    return 1 / Math.sin((FOV * Math.PI) / 360);
  }

  function frameSize(scale) {
    const dpr = Math.min(window.devicePixelRatio || 1, 2);
    let w = Math.max(16, Math.round(view.clientWidth * dpr * scale));
    let h = Math.max(16, Math.round(view.clientHeight * dpr * scale));
    const k = Math.min(1, MAX_SIDE / Math.max(w, h));
    return [Math.max(16, Math.round(w * k)), Math.max(16, Math.round(h * k))];
  }

  // The crop sliders (percent of each axis) as the server's voxel box
  // "X0,X1,Y0,Y1,Z0,Z1", or null for the whole volume.
  function cropBox() {
    const v = state.volumes.find((x) => x.name === ui.volume.value);
    const pct = ui.crop.map((s) => Number(s.value));
    if (!v || pct.every((x, i) => x === (i % 2 ? 100 : 0))) return null;
    const box = [];
    for (let a = 0; a < 3; a++) {
      const d = v.dims[a];
      const lo = Math.min(pct[2 * a], pct[2 * a + 1]), hi = Math.max(pct[2 * a], pct[2 * a + 1]);
      let x0 = Math.floor((lo / 100) * d), x1 = Math.ceil((hi / 100) * d);
      if (x1 <= x0) x1 = Math.min(d, x0 + 1);
      if (x1 <= x0) x0 = x1 - 1;
      box.push(x0, x1);
    }
    return box.join(',');
  }

  // The crop sliders as "X0,X1,Y0,Y1,Z0,Z1" in percent (what a link
  // holds: the sliders come back exactly, and cropBox() gives the same
  // voxels from them), or null for the whole volume.
  function cropPercent() {
    const pct = ui.crop.map((s) => s.value);
    return pct.every((x, i) => Number(x) === (i % 2 ? 100 : 0)) ? null : pct.join(',');
  }

  // What the transfer-function picker stands for: a preset's name, or
  // the editor's points as a custom spec.
  function tfSpec() {
    return ui.tf.value === CUSTOM ? editor.spec() : ui.tf.value;
  }

  // The view as the page's query: every number already in the text both
  // the link and the frame request use, so a page opened at the link
  // asks for the same frame to the byte.
  function viewParams() {
    const p = new URLSearchParams();
    if (ui.volume.value) p.set('volume', ui.volume.value);
    p.set('az', cam.az.toFixed(2));
    p.set('el', cam.el.toFixed(2));
    p.set('zoom', cam.zoom.toFixed(4));
    if (ui.tf.value) p.set('tf', tfSpec());
    p.set('algo', ui.algo.value);
    p.set('interp', ui.interp.value);
    p.set('blend', ui.blend.value);
    if (ui.blend.value === 'iso') p.set('iso', ui.iso.value);
    if (wl.width > 0) {
      p.set('wl_level', wl.level.toFixed(2));
      p.set('wl_width', wl.width.toFixed(2));
    }
    p.set('compositing', ui.compositing.value);
    p.set('skip', ui.skip.value);
    const crop = cropPercent();
    if (crop) p.set('crop', crop);
    if (ui.shade.checked) p.set('shade', '1');
    // Edges: gradient opacity ramping from 0 up to the slider's value
    if (Number(ui.edges.value) > 0) p.set('grad_opacity', `0,${ui.edges.value}`);
    if (ui.ortho.checked) p.set('ortho', '1');
    return p;
  }

  function buildUrl(kind) {
    const p = viewParams();
    // The link's zoom and crop are the viewer's; the server takes a
    // distance and a voxel box.
    p.set('dist', (fitDistance() / Number(p.get('zoom'))).toFixed(4));
    p.delete('zoom');
    p.delete('crop');
    const crop = cropBox();
    if (crop) p.set('crop', crop);
    const scale = kind === 'drag' ? state.adapt.scale : 1;
    const step = kind === 'drag' ? state.adapt.step : 1;
    if (step !== 1) p.set('step', String(step));
    const [w, h] = frameSize(scale);
    p.set('w', w);
    p.set('h', h);
    if (kind === 'final') {
      p.set('format', 'png');
    } else {
      p.set('format', 'jpeg');
      p.set('quality', kind === 'drag' ? '70' : '85');
    }
    return { url: '/render?' + p.toString(), w, h, scale, step };
  }

  // Orientation labels on the frame's edges: the patient direction
  // (R/L, A/P, S/I) each edge faces, from az/el in the server's RAS world
  // (docs/SERVER.md, "World coordinates": az 0 = the anterior view, 90 =
  // the patient's left, el 90 = from above). The image's right is
  // (-cos az, -sin az, 0) in RAS, its up (sin az sin el, -cos az sin el,
  // cos el); an edge takes the axis it runs most nearly along.
  function showOrientation() {
    const a = cam.az * Math.PI / 180, e = cam.el * Math.PI / 180;
    const right = [-Math.cos(a), -Math.sin(a), 0];
    const up = [Math.sin(a) * Math.sin(e), -Math.cos(a) * Math.sin(e), Math.cos(e)];
    const name = (v, s) => {
      const k = [0, 1, 2].reduce((m, i) => (Math.abs(v[i]) > Math.abs(v[m]) ? i : m), 0);
      return (v[k] * s > 0 ? 'RAS' : 'LPI')[k];
    };
    const edges = { 'or-r': [right, 1], 'or-l': [right, -1], 'or-t': [up, 1], 'or-b': [up, -1] };
    for (const [id, [v, s]] of Object.entries(edges)) {
      const node = document.getElementById(id);
      if (node) node.textContent = name(v, s);
    }
  }

  function request() {
    showOrientation();
    state.dirty = true;
    scheduleLink();
    pump();
  }

  // ---- the view in the address ------------------------------------------

  // Written at most every 150 ms while the view moves (browsers throttle
  // a page that replaces its history entry too often), and at once when
  // a resting frame is asked for, so the address is current by the time
  // the full-size picture shows.
  let linkTimer = 0;
  function scheduleLink() {
    if (!linkTimer) linkTimer = setTimeout(writeLink, 150);
  }

  function writeLink() {
    clearTimeout(linkTimer);
    linkTimer = 0;
    // Not before start() has read the address: that would overwrite a
    // shared link with the defaults.
    if (!state.ready) return;
    const q = viewParams().toString();
    if (q !== location.search.slice(1)) {
      history.replaceState(null, '', `${location.pathname}?${q}${location.hash}`);
    }
  }

  function setSelect(sel, value) {
    if ([...sel.options].some((o) => o.value === value)) sel.value = value;
  }

  // Applies a link's query: anything missing or malformed keeps its
  // default (a hand-edited link should open a view, not an error).
  function applyLink(q) {
    const num = (k, lo, hi) => {
      const x = q.has(k) ? Number(q.get(k)) : NaN;
      return Number.isFinite(x) ? Math.max(lo, Math.min(hi, x)) : null;
    };
    const bad = [];
    if (q.has('volume')) {
      if (state.volumes.some((v) => v.name === q.get('volume'))) ui.volume.value = q.get('volume');
      else bad.push(`volume '${q.get('volume')}' is not loaded`);
    }
    cam.az = num('az', -1e6, 1e6) ?? cam.az;
    cam.az = ((cam.az % 360) + 540) % 360 - 180;
    cam.el = num('el', -89, 89) ?? cam.el;
    cam.zoom = num('zoom', 0.25, 8) ?? cam.zoom;
    const ww = num('wl_width', 0, WL.width[1]);
    if (ww !== null && ww >= WL.width[0]) {
      wl.width = ww;
      wl.level = num('wl_level', ...WL.level) ?? wl.level;
    }
    for (const k of ['algo', 'interp', 'blend', 'compositing', 'skip']) {
      if (q.has(k)) setSelect(ui[k], q.get(k));
    }
    const iso = num('iso', 0, 255);
    if (iso !== null) ui.iso.value = String(Math.round(iso));
    ui.shade.checked = q.get('shade') === '1';
    const edges = (q.get('grad_opacity') || '').split(',');
    const ramp = edges.length === 2 && edges[0] === '0' ? Number(edges[1]) : 0;
    ui.edges.value = String(Number.isInteger(ramp) && ramp > 0 && ramp <= 60 ? ramp : 0);
    ui.ortho.checked = q.get('ortho') === '1';
    const crop = (q.get('crop') || '').split(',').map(Number);
    if (crop.length === 6 && crop.every((x) => Number.isInteger(x) && x >= 0 && x <= 100)) {
      ui.crop.forEach((s, i) => { s.value = String(crop[i]); });
    }
    if (q.has('tf')) {
      const t = q.get('tf');
      const points = state.presets[t] ? null : window.cuboidTfEditor.parseSpec(t);
      if (state.presets[t] || points) state.tfAuto = false;
      if (state.presets[t]) { ui.tf.value = t; editor.set(state.presets[t]); }
      else if (points) { editor.set(points); selectCustom(); }
      else bad.push(`tf '${t.slice(0, 40)}' is neither a preset nor a custom spec`);
    }
    // Not an error banner: the next good frame would hide it at once.
    if (bad.length) console.warn('link: ' + bad.join('; ') + ' (kept the default)');
  }

  function currentKind() {
    if (state.interactive) return 'drag';
    if (state.orbiting) return 'orbit';
    return 'final';
  }

  async function pump() {
    if (state.inFlight || !state.dirty || !ui.volume.value) return;
    state.dirty = false;
    const kind = currentKind();
    state.needFinal = kind !== 'final';
    const { url, w, h, scale, step } = buildUrl(kind);
    const algo = ui.algo.value, skip = ui.skip.value, blend = ui.blend.value;
    const shade = ui.shade.checked, edges = Number(ui.edges.value);
    const iso = blend === 'iso' ? Number(ui.iso.value) : null;
    const crop = cropBox();
    const tf = tfSpec();
    if (kind === 'final') writeLink();
    state.inFlight = true;
    const t0 = performance.now();
    let retryMs = 0;
    try {
      // no-store: every frame is really rendered, so the panel shows the
      // server's work, not the browser cache's.
      const resp = await fetch(url, { cache: 'no-store' });
      const body = await resp.blob();
      const rtt = performance.now() - t0;
      if (!resp.ok) {
        await showHttpError(resp, body);
        // Busy (503) or failing: wait before asking again, as told by
        // Retry-After, instead of hammering the server from orbit mode.
        const ra = parseFloat(resp.headers.get('Retry-After'));
        retryMs = resp.status === 503 ? (Number.isFinite(ra) ? ra * 1000 : 1000) : 0;
        if (resp.status >= 500 && !retryMs) retryMs = 1000;
      } else {
        hideError();
        show(body, resp, { algo, skip, blend, shade, edges, iso, crop, tf, rtt, w, h, kind, scale, step, url,
          wl: wl.width > 0 ? [wl.level, wl.width] : null });
      }
    } catch (e) {
      showError('cannot reach the server: ' + e.message);
      retryMs = 1000;
    } finally {
      state.inFlight = false;
    }
    if (retryMs) {
      state.dirty = true;
      state.inFlight = true; // hold other requests until the retry
      setTimeout(() => { state.inFlight = false; pump(); }, retryMs);
      return;
    }
    if (state.orbiting) advanceOrbit();
    if (!state.dirty && state.needFinal && !state.interactive && !state.orbiting) {
      state.dirty = true; // the camera rests: fetch the full-size PNG
    }
    if (state.dirty) pump();
  }

  // ---- timing -----------------------------------------------------------

  function parseServerTiming(header) {
    const out = {};
    if (!header) return out;
    for (const part of header.split(',')) {
      const [name, ...params] = part.trim().split(';');
      for (const p of params) {
        const [k, v] = p.trim().split('=');
        if (k === 'dur') out[name.trim()] = parseFloat(v);
      }
    }
    return out;
  }

  // X-Cuboid-Frame: "volume=..; algo=..; rays=..; samples=..; skipped=..; ..."
  function parseFrameHeader(header) {
    const out = {};
    if (!header) return out;
    for (const part of header.split(';')) {
      const [k, v] = part.trim().split('=');
      if (k) out[k] = v;
    }
    return out;
  }

  function fmt(x) {
    if (x === undefined || Number.isNaN(x)) return '–';
    return x < 10 ? x.toFixed(2) : x < 100 ? x.toFixed(1) : x.toFixed(0);
  }

  function show(blob, resp, f) {
    const url = URL.createObjectURL(blob);
    img.src = url;
    if (state.shownUrl) URL.revokeObjectURL(state.shownUrl);
    state.shownUrl = url;

    const st = parseServerTiming(resp.headers.get('Server-Timing'));
    const now = performance.now();
    state.frames++;
    state.kinds[f.kind]++;
    state.doneTimes.push(now);
    while (state.doneTimes.length && now - state.doneTimes[0] > 1000) state.doneTimes.shift();
    const fps = state.doneTimes.length > 1
      ? (state.doneTimes.length - 1) * 1000 / (now - state.doneTimes[0]) : 0;

    ui.queue.textContent = fmt(st.queue);
    ui.render.textContent = fmt(st.render);
    ui.encode.textContent = fmt(st.encode);
    ui.rtt.textContent = fmt(f.rtt);
    ui.fps.textContent = fps ? fps.toFixed(1) : '–';
    ui.size.textContent = `${f.w}×${f.h} ${f.kind === 'final' ? 'PNG' : 'JPEG'}`;
    ui.scale.textContent = `${f.scale.toFixed(2)}×${f.step !== 1 ? `, step ${f.step}` : ''}`;
    if (f.kind === 'drag') {
      state.dragLog.push({ scale: f.scale, step: f.step, rtt: f.rtt, target: 1000 / targetFps() });
      if (state.dragLog.length > HISTORY) state.dragLog.shift();
      adapt(f.scale, f.step, f.rtt);
    }
    // The share of the rays' samples jumped over in empty space.
    const fh = parseFrameHeader(resp.headers.get('X-Cuboid-Frame'));
    const samples = parseInt(fh.samples, 10), skipped = parseInt(fh.skipped, 10);
    const share = samples > 0 && skipped >= 0 ? (100 * skipped) / samples : NaN;
    ui.skipped.textContent = Number.isFinite(share) ? `${share.toFixed(0)} %` : '–';
    ui.frames.textContent = String(state.frames);
    ui.mode.textContent = f.kind === 'final' ? 'full' : f.kind;

    if (st.render !== undefined) {
      const h = state.history[f.algo];
      h.push(st.render);
      if (h.length > HISTORY) h.shift();
      drawSpark();
    }
    window.cuboidViewer.last = { timing: st, rtt: f.rtt, fps, w: f.w, h: f.h,
      kind: f.kind, algo: f.algo, bytes: blob.size, skip: f.skip, blend: f.blend, shade: f.shade, edges: f.edges, iso: f.iso, crop: f.crop,
      tf: f.tf, skippedShare: share, scale: f.scale, step: f.step, wl: f.wl, url: f.url };
  }

  // The next drag frame's scale and step from this one's round trip: the
  // time is about proportional to the pixels (scale squared), so the
  // scale that would have met the target is scale * sqrt(target / rtt);
  // the scale moves halfway there (in the log), so that one odd frame does
  // not swing it. Too slow at the smallest scale, the sample step doubles
  // (up to MAX_STEP); twice as fast as the target, it halves before the scale grows.
  function adapt(scale, step, rtt) {
    const a = state.adapt;
    const target = 1000 / targetFps();
    const ratio = target / Math.max(rtt, 1);
    if (step > 1 && ratio > 2) {
      a.scale = scale;
      a.step = step / 2;
      return;
    }
    const want = scale * Math.sqrt(ratio);
    a.scale = +Math.max(MIN_SCALE, Math.min(1, Math.sqrt(scale * want))).toFixed(3);
    a.step = step;
    if (want < MIN_SCALE && ratio < 0.8 && step < MAX_STEP) a.step = step * 2;
  }

  function targetFps() {
    const x = Number(ui.fpsTarget.value);
    return Number.isFinite(x) && x > 0 ? Math.min(120, x) : 20;
  }

  function median(a) {
    if (!a.length) return NaN;
    const s = [...a].sort((x, y) => x - y);
    return s[s.length >> 1];
  }

  // A canvas's 2-d context in CSS pixels, its backing store sized for the
  // device's pixel ratio, cleared; and its size [g, width, height].
  function canvas2d(c, defaultHeight) {
    const dpr = window.devicePixelRatio || 1;
    const cw = c.clientWidth || 300, ch = c.clientHeight || defaultHeight;
    if (c.width !== Math.round(cw * dpr)) { c.width = Math.round(cw * dpr); c.height = Math.round(ch * dpr); }
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, cw, ch);
    return [g, cw, ch];
  }

  function drawSpark() {
    const [g, cw, ch] = canvas2d(ui.spark, 90);
    let max = 1;
    for (const a of ALGOS) for (const v of state.history[a]) max = Math.max(max, v);
    max *= 1.1;
    g.strokeStyle = 'rgba(255,255,255,0.08)';
    g.lineWidth = 1;
    for (let i = 1; i < 4; i++) {
      const y = Math.round((ch * i) / 4) + 0.5;
      g.beginPath(); g.moveTo(0, y); g.lineTo(cw, y); g.stroke();
    }
    g.fillStyle = 'rgba(216,222,233,0.5)';
    g.font = '10px system-ui, sans-serif';
    g.fillText(`${fmt(max)} ms`, 4, 11);
    const parts = [];
    for (const a of ALGOS) {
      const h = state.history[a];
      if (!h.length) continue;
      g.strokeStyle = COLORS[a];
      g.lineWidth = 1.5;
      g.beginPath();
      h.forEach((v, i) => {
        const x = (cw * (i + HISTORY - h.length)) / (HISTORY - 1);
        const y = ch - (ch - 4) * (v / max) - 1;
        if (i === 0) g.moveTo(x, y); else g.lineTo(x, y);
      });
      g.stroke();
      // A dot on the newest value, so a series of one frame shows too.
      const lx = cw, ly = ch - (ch - 4) * (h[h.length - 1] / max) - 1;
      g.fillStyle = COLORS[a];
      g.beginPath(); g.arc(lx - 2, ly, 2, 0, 2 * Math.PI); g.fill();
      parts.push(`<span><i style="background:${COLORS[a]}"></i>${a} ${fmt(median(h))} ms</span>`);
    }
    ui.legend.innerHTML = parts.join('');
  }

  // ---- errors -----------------------------------------------------------

  async function showHttpError(resp, body) {
    let msg = `${resp.status} ${resp.statusText}`;
    try {
      const j = JSON.parse(await body.text());
      if (j && j.error) msg += ': ' + j.error;
    } catch (_) { /* not JSON: the status line says enough */ }
    showError(msg);
  }

  function showError(msg) {
    ui.error.textContent = msg;
    ui.error.hidden = false;
  }

  function hideError() {
    ui.error.hidden = true;
  }

  // ---- interaction ------------------------------------------------------

  const pointers = new Map();
  let pinchStart = null;

  function pinchDistance() {
    const [a, b] = [...pointers.values()];
    return Math.hypot(a.x - b.x, a.y - b.y);
  }

  // What a drag does: orbit, or window/level (right button, or Shift
  // with the left; as in a medical viewer).
  let dragMode = 'orbit';

  view.addEventListener('pointerdown', (e) => {
    if (e.target.closest('.panel')) return;
    view.setPointerCapture(e.pointerId);
    if (pointers.size === 0) dragMode = e.button === 2 || e.shiftKey ? 'wl' : 'orbit';
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY });
    if (pointers.size === 2) pinchStart = { d: pinchDistance(), zoom: cam.zoom };
    state.interactive = true;
    view.classList.add('dragging');
    ui.hint.classList.add('gone');
  });

  view.addEventListener('pointermove', (e) => {
    const p = pointers.get(e.pointerId);
    if (!p) return;
    const dx = e.clientX - p.x, dy = e.clientY - p.y;
    p.x = e.clientX; p.y = e.clientY;
    if (pointers.size >= 2 && pinchStart) {
      const d = pinchDistance();
      if (pinchStart.d > 0) setZoom(pinchStart.zoom * (d / pinchStart.d));
      return;
    }
    if (dragMode === 'wl') {
      moveWindow(dx, dy);
      return;
    }
    orbitBy(dx * 0.4, dy * 0.4);
  });
  // The right button drags window/level: no menu.
  view.addEventListener('contextmenu', (e) => {
    if (!e.target.closest('.panel')) e.preventDefault();
  });

  function orbitBy(daz, del) {
    cam.az -= daz;
    cam.el = Math.max(-89, Math.min(89, cam.el + del));
    cam.az = ((cam.az % 360) + 540) % 360 - 180;
    request();
  }

  // Window/level by a drag of (dx, dy) pixels: right widens the window
  // (by a factor, so that a narrow one stays fine-grained), down raises
  // the level (by a share of the width). A first move starts from the
  // window that changes nothing: all 256 values.
  function moveWindow(dx, dy) {
    if (!(wl.width > 0)) { wl.width = 255; wl.level = 127.5; }
    const clamp = (x, [lo, hi]) => Math.max(lo, Math.min(hi, x));
    wl.width = clamp(wl.width * Math.exp(dx * 0.006), WL.width);
    wl.level = clamp(wl.level + dy * Math.max(0.25, wl.width / 300), WL.level);
    windowChanged();
    request();
  }

  function resetWindow() {
    wl.width = 0;
    wl.level = 127.5;
    windowChanged();
    request();
  }

  function endPointer(e) {
    if (!pointers.delete(e.pointerId)) return;
    if (pointers.size === 0) dragMode = 'orbit';
    if (pointers.size < 2) pinchStart = null;
    if (pointers.size === 0) {
      state.interactive = false;
      view.classList.remove('dragging');
      request(); // the full-size PNG at the resting camera
    }
  }
  view.addEventListener('pointerup', endPointer);
  view.addEventListener('pointercancel', endPointer);

  function setZoom(z) {
    cam.zoom = Math.max(0.25, Math.min(8, z));
    request();
  }

  let wheelTimer = 0;
  view.addEventListener('wheel', (e) => {
    e.preventDefault();
    state.interactive = true;
    setZoom(cam.zoom * Math.exp(-e.deltaY * 0.0015));
    clearTimeout(wheelTimer);
    wheelTimer = setTimeout(() => { state.interactive = false; request(); }, 200);
  }, { passive: false });

  // Keyboard: arrows orbit (Shift+arrows: window/level), + and - zoom,
  // R resets the camera, W the window. Frames while keys repeat are drag
  // frames; the PNG follows 250 ms after the last key.
  let keyTimer = 0;
  document.addEventListener('keydown', (e) => {
    if (e.target.closest && e.target.closest('input, select, textarea, button, .tfed')) return;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key;
    const arrows = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };
    let act = null;
    if (arrows[k] && e.shiftKey) act = () => moveWindow(arrows[k][0] * 8, arrows[k][1] * 8);
    else if (arrows[k]) act = () => orbitBy(-arrows[k][0] * 5, -arrows[k][1] * 5);
    else if (k === '+' || k === '=') act = () => setZoom(cam.zoom * 1.1);
    else if (k === '-' || k === '_') act = () => setZoom(cam.zoom / 1.1);
    else if (k === 'r' || k === 'R') { reset(); e.preventDefault(); return; }
    else if (k === 'w' || k === 'W') { resetWindow(); e.preventDefault(); return; }
    if (!act) return;
    e.preventDefault();
    ui.hint.classList.add('gone');
    state.interactive = true;
    act();
    clearTimeout(keyTimer);
    keyTimer = setTimeout(() => { state.interactive = false; request(); }, 250);
  });

  function reset() {
    cam.az = HOME.az; cam.el = HOME.el; cam.zoom = HOME.zoom;
    request();
  }
  view.addEventListener('dblclick', (e) => {
    if (!e.target.closest('.panel')) reset();
  });
  ui.reset.addEventListener('click', reset);

  // Orbit: the next frame is asked for as soon as one arrives, turning
  // by the time it took, so the spin speed does not depend on the frame
  // rate and the frame rate is as high as the server allows.
  let lastOrbit = 0;
  function advanceOrbit() {
    const now = performance.now();
    const dt = lastOrbit ? Math.min(now - lastOrbit, 250) : 16;
    lastOrbit = now;
    cam.az = ((cam.az + dt * 0.045 + 180) % 360) - 180; // 45 deg/s
    state.dirty = true;
  }
  ui.orbit.addEventListener('click', () => {
    state.orbiting = !state.orbiting;
    ui.orbit.setAttribute('aria-pressed', String(state.orbiting));
    ui.orbit.textContent = state.orbiting ? 'Stop' : 'Orbit';
    lastOrbit = 0;
    request();
  });

  // First, so that the frame the change asks for has the volume's preset.
  ui.volume.addEventListener('change', () => {
    if (state.tfAuto) pickPreset();
    loadHistogram();
  });
  for (const el of [ui.volume, ui.algo, ui.interp, ui.blend, ui.compositing, ui.skip, ui.shade, ui.ortho]) {
    el.addEventListener('change', () => { showInfo(); request(); });
  }

  ui.wlReset.addEventListener('click', resetWindow);

  ui.copy.addEventListener('click', async () => {
    writeLink();
    const href = location.href;
    let ok = false;
    try {
      await navigator.clipboard.writeText(href);
      ok = true;
    } catch (_) {
      // No clipboard API here (an insecure origin, or denied): the old
      // way, through a selected text field.
      const t = document.createElement('textarea');
      t.value = href;
      document.body.appendChild(t);
      t.select();
      try { ok = document.execCommand('copy'); } catch (_) { ok = false; }
      t.remove();
    }
    if (ok) window.cuboidViewer.copied = href;
    ui.copy.textContent = ok ? 'Copied' : 'Copy failed';
    setTimeout(() => { ui.copy.textContent = 'Copy link'; }, 1500);
  });

  // ---- transfer-function editor -------------------------------------------

  // An edit makes the curve a custom TF; while a point is dragged the
  // frames are the small JPEGs of any drag, and the PNG follows at rest.
  const editor = window.cuboidTfEditor.create(ui.tfCanvas, (dragging) => {
    selectCustom();
    state.interactive = dragging;
    drawColorbar();
    request();
  });

  function selectCustom() {
    if (![...ui.tf.options].some((o) => o.value === CUSTOM)) option(ui.tf, CUSTOM, 'custom');
    ui.tf.value = CUSTOM;
    ui.tfName.textContent = CUSTOM;
    lastTf = CUSTOM;
  }

  // A preset picked: the editor starts from its points (the custom
  // entry keeps the last edited curve).
  let customPoints = null;
  ui.tf.addEventListener('change', () => {
    if (lastTf === CUSTOM) customPoints = editor.points();
    if (ui.tf.value === CUSTOM) {
      if (customPoints) editor.set(customPoints);
    } else {
      editor.set(state.presets[ui.tf.value] || []);
    }
    ui.tfName.textContent = ui.tf.value;
    lastTf = ui.tf.value;
    state.tfAuto = false;
    drawColorbar();
    request();
  });

  // The histogram behind the curve, and what its value axis means in the
  // file (GET /volumes/NAME/histogram).
  async function loadHistogram() {
    const name = ui.volume.value;
    editor.setHistogram(null);
    state.source = null;
    windowChanged();
    try {
      const h = await getJson('/volumes/' + encodeURIComponent(name) + '/histogram');
      if (ui.volume.value !== name) return;
      editor.setHistogram(h.bins);
      state.source = h.source;
      windowChanged();
    } catch (_) { /* no histogram: the curve alone */ }
  }

  // ---- window/level, the colour bar and the value axis ------------------

  // An 8-bit value of the volume in the file's values (the histogram's
  // source: k stands for lo + k / 255 (hi - lo)), or the 8-bit value
  // itself where there is no linear map.
  function toSource(k) {
    const s = state.source;
    return s ? s.lo + (k / 255) * (s.hi - s.lo) : k;
  }
  function sourceUnits() {
    const s = state.source;
    return s ? (s.units || '') : '(8-bit)';
  }
  function fmtValue(x) {
    const a = Math.abs(x);
    return String(+(a >= 100 ? x.toFixed(0) : a >= 1 ? x.toFixed(1) : x.toPrecision(2)));
  }
  // The window in 8-bit values: [lo, hi], or null for none.
  function windowRange() {
    return wl.width > 0 ? [wl.level - wl.width / 2, wl.level + wl.width / 2] : null;
  }
  // The TF value that volume value k (8-bit) is classified by.
  function tfValueAt(k) {
    const r = windowRange();
    return r ? ((k - r[0]) / (r[1] - r[0])) * 255 : k;
  }

  // After a change of the window, the TF or the volume: the editor's
  // histogram follows the window, the readout and the colour bar too.
  function windowChanged() {
    const r = windowRange();
    editor.setAxis(r ? (t) => r[0] + (t / 255) * (r[1] - r[0]) : null);
    const u = sourceUnits();
    const scale = state.source ? (state.source.hi - state.source.lo) / 255 : 1;
    ui.wl.textContent = r
      ? `W ${fmtValue(wl.width * scale)} / L ${fmtValue(toSource(wl.level))} ${u}`.trim()
      : 'none (right-drag the view)';
    const lo = r ? r[0] : 0, hi = r ? r[1] : 255;
    ui.tfAxis.textContent = `curve axis: ${fmtValue(toSource(lo))} … ${fmtValue(toSource(hi))} ${u}`.trim();
    drawColorbar();
  }

  // Ticks at round numbers of the file's values across the volume's
  // 8-bit range.
  function ticks(a, b, n) {
    const span = Math.abs(b - a) || 1;
    const raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((x) => x >= raw);
    const out = [];
    for (let x = Math.ceil(Math.min(a, b) / step) * step; x <= Math.max(a, b) + 1e-9; x += step) out.push(+x.toPrecision(12));
    return out;
  }

  // The colour bar: the colour and opacity (drawn over grey, as they
  // would show) that each 8-bit value of the volume gets from the TF
  // and the window, with the file's values on the axis and the window's
  // ends marked.
  function drawColorbar() {
    const [g, cw, ch] = canvas2d(ui.colorbar, 34);
    const PAD = 7, BAR = 12, iw = cw - 2 * PAD;
    const pts = editor.points();
    if (!pts.length) return;
    const colourAt = window.cuboidTfEditor.colourAt;
    for (let x = 0; x < iw; x++) {
      const t = Math.max(0, Math.min(255, tfValueAt((x / (iw - 1)) * 255)));
      const rgb = colourAt(pts, t);
      // opacity between the neighbouring points, as the server's TF
      let i = 0;
      while (i < pts.length - 1 && pts[i + 1][0] < t) i++;
      const p0 = pts[i], p1 = pts[Math.min(i + 1, pts.length - 1)];
      const a = p1[0] > p0[0] && t > p0[0] ? p0[4] + ((t - p0[0]) / (p1[0] - p0[0])) * (p1[4] - p0[4])
        : t <= p0[0] ? p0[4] : p1[4];
      const k = Math.sqrt(Math.max(0, Math.min(1, a)));
      g.fillStyle = `rgb(${rgb.map((v) => Math.round(255 * (v * k + 0.12 * (1 - k)))).join(',')})`;
      g.fillRect(PAD + x, 2, 1, BAR);
    }
    g.strokeStyle = 'rgba(255,255,255,0.25)';
    g.strokeRect(PAD - 0.5, 1.5, iw + 1, BAR + 1);
    const xOf = (k) => PAD + (k / 255) * iw;
    const r = windowRange();
    if (r) {
      g.fillStyle = '#ffb454';
      for (const k of r) {
        if (k < 0 || k > 255) continue;
        g.beginPath();
        g.moveTo(xOf(k), 2 + BAR);
        g.lineTo(xOf(k) - 4, 2 + BAR + 6);
        g.lineTo(xOf(k) + 4, 2 + BAR + 6);
        g.fill();
      }
    }
    g.fillStyle = 'rgba(216,222,233,0.75)';
    g.font = '10px system-ui, sans-serif';
    g.textBaseline = 'bottom';
    const a = toSource(0), b = toSource(255);
    for (const v of ticks(a, b, 4)) {
      const x = xOf(b === a ? 0 : ((v - a) / (b - a)) * 255);
      g.fillRect(Math.round(x), 2 + BAR, 1, 3);
      const text = fmtValue(v);
      const tw = g.measureText(text).width;
      g.fillText(text, Math.max(0, Math.min(cw - tw, x - tw / 2)), ch);
    }
  }

  // ---- the volume's own preset ------------------------------------------

  // A CT (values in Hounsfield units: air near -1000, so the loader's
  // window starts well below 0) gets ct-bone; everything else, MRI
  // included, mri. No loader records the modality (NIfTI's intent and
  // NRRD's content fields do not say it reliably), so the value range
  // decides.
  function presetFor(v) {
    const lo = v && v.window ? v.window[0] : 0;
    const name = lo < -200 ? 'ct-bone' : 'mri';
    return state.presets[name] ? name : null;
  }

  function pickPreset() {
    const name = presetFor(state.volumes.find((x) => x.name === ui.volume.value));
    if (!name || ui.tf.value === name) return;
    ui.tf.value = name;
    editor.set(state.presets[name]);
    ui.tfName.textContent = name;
    lastTf = name;
  }

  // ---- download and the TF as a file ------------------------------------

  // A full-resolution PNG of the view: the resting frame's parameters at
  // the view's aspect, as large as the server serves (--max-pixels, from
  // /volumes) up to DOWNLOAD_SIDE on the longer side.
  function downloadSize() {
    const [w0, h0] = frameSize(1);
    const k = Math.max(1, Math.min(DOWNLOAD_SIDE / Math.max(w0, h0), Math.sqrt(state.maxPixels / (w0 * h0))));
    let w = Math.floor(w0 * k), h = Math.floor(h0 * k);
    while (w * h > state.maxPixels) { w--; h = Math.floor((w * h0) / w0); }
    return [w, h];
  }

  function saveBlob(blob, name) {
    const a = document.createElement('a');
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  }

  ui.download.addEventListener('click', async () => {
    const [w, h] = downloadSize();
    const p = new URLSearchParams(buildUrl('final').url.slice('/render?'.length));
    p.set('w', w);
    p.set('h', h);
    const label = ui.download.textContent;
    ui.download.disabled = true;
    ui.download.textContent = 'Rendering…';
    try {
      const r = await fetch('/render?' + p.toString(), { cache: 'no-store' });
      const body = await r.blob();
      if (!r.ok) { await showHttpError(r, body); return; }
      const name = `cuboid-${ui.volume.value}-${w}x${h}.png`;
      window.cuboidViewer.downloaded = { name, w, h, bytes: body.size, query: p.toString() };
      saveBlob(body, name);
    } catch (e) {
      showError('download: ' + e.message);
    } finally {
      ui.download.disabled = false;
      ui.download.textContent = label;
    }
  });

  // The TF file: the curve's points and the window, which together say
  // how each value is drawn. Loading one checks the points as the
  // server would and makes them the custom TF.
  ui.tfSave.addEventListener('click', () => {
    // The points as the spec has them: what the server drew.
    const spec = editor.spec();
    const doc = {
      format: 'cuboid-tf', version: 1, volume: ui.volume.value, spec,
      points: window.cuboidTfEditor.parseSpec(spec),
      window: wl.width > 0 ? { level: wl.level, width: wl.width,
        source: state.source ? [toSource(wl.level - wl.width / 2), toSource(wl.level + wl.width / 2)] : null } : null,
    };
    const name = `cuboid-tf-${ui.tf.value}.json`;
    window.cuboidViewer.savedTf = { name, doc };
    saveBlob(new Blob([JSON.stringify(doc, null, 1)], { type: 'application/json' }), name);
  });
  ui.tfLoad.addEventListener('click', () => ui.tfFile.click());
  ui.tfFile.addEventListener('change', async () => {
    const f = ui.tfFile.files[0];
    ui.tfFile.value = '';
    if (!f) return;
    try {
      const doc = JSON.parse(await f.text());
      const ed = window.cuboidTfEditor;
      const points = doc && Array.isArray(doc.points) ? ed.parseSpec(ed.formatSpec(doc.points)) : null;
      if (!points) throw new Error('no valid "points" [[v, r, g, b, a], ...] in it');
      const w = doc.window;
      if (w && !(w.width >= WL.width[0] && w.width <= WL.width[1] && w.level >= WL.level[0] && w.level <= WL.level[1])) {
        throw new Error('"window" out of range');
      }
      editor.set(points);
      selectCustom();
      wl.width = w ? w.width : 0;
      wl.level = w ? w.level : 127.5;
      windowChanged();
      hideError();
      window.cuboidViewer.loadedTf = f.name;
      request();
    } catch (e) {
      showError(`transfer function ${f.name}: ${e.message}`);
    }
  });
  for (const el of ui.crop) el.addEventListener('input', request);
  ui.iso.addEventListener('input', request);
  ui.edges.addEventListener('input', request);
  ui.cropReset.addEventListener('click', () => {
    ui.crop.forEach((s, i) => { s.value = i % 2 ? 100 : 0; });
    request();
  });

  let resizeTimer = 0;
  new ResizeObserver(() => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(request, 120);
  }).observe(view);

  // ---- start-up ---------------------------------------------------------

  function showInfo() {
    const v = state.volumes.find((x) => x.name === ui.volume.value);
    if (!v) { ui.info.textContent = ''; return; }
    const mib = (v.resident_bytes / 1048576).toFixed(1);
    ui.info.textContent = `${v.name}: ${v.dims.join('×')} ${v.source_type}, ` +
      `${v.nbricks.join('×')} bricks of ${v.brick}³, ${mib} MiB resident`;
  }

  function option(sel, value, text) {
    const o = document.createElement('option');
    o.value = value;
    o.textContent = text;
    sel.appendChild(o);
  }

  async function getJson(path) {
    const r = await fetch(path);
    if (!r.ok) throw new Error(`${path}: ${r.status} ${r.statusText}`);
    return r.json();
  }

  async function start() {
    try {
      const [vols, tfs] = await Promise.all([getJson('/volumes'), getJson('/tf')]);
      state.volumes = vols.volumes.filter((v) => v.status === 'loaded');
      for (const v of state.volumes) option(ui.volume, v.name, v.name);
      if (vols.default) ui.volume.value = vols.default;
      const failed = vols.volumes.filter((v) => v.status !== 'loaded');
      for (const t of tfs.presets) {
        option(ui.tf, t.name, t.name);
        state.presets[t.name] = t.points;
      }
      if (Number.isFinite(vols.max_pixels)) state.maxPixels = vols.max_pixels;
      ui.tf.value = tfs.default || 'grey';
      editor.set(state.presets[ui.tf.value] || []);
      applyLink(new URLSearchParams(location.search));
      if (state.tfAuto) pickPreset(); // for the link's volume; a link's tf wins
      ui.tfName.textContent = ui.tf.value;
      lastTf = ui.tf.value;
      state.ready = true;
      if (!state.volumes.length) {
        showError('the server has no volume loaded' +
          (failed.length ? ` (${failed.length} failed: ${failed[0].error})` : ''));
        return;
      }
      if (failed.length) {
        ui.info.title = failed.map((v) => `${v.file}: ${v.error}`).join('\n');
      }
      showInfo();
      loadHistogram();
      request();
    } catch (e) {
      showError('cannot load the volume list: ' + e.message);
    }
  }

  drawSpark();
  start();
})();

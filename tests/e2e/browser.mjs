// browser.mjs - end-to-end test of the viewer: Debian's chromium driven by
// playwright-core against a running cuboidd.
//
//   node browser.mjs URL SCREENSHOT.png [SLOW_URL]
//
// Checks: the page loads and shows a frame; a drag produces new frames
// (small JPEGs while dragging, a full-size PNG after release) and the
// timing panel updates; switching the traversal renders with it; a server
// error is shown in the page; orbit spins; a screenshot is saved.
// The transfer-function editor: a point added and dragged changes the
// frame and the address, a fresh page at that address draws the same PNG,
// a mangled address opens the defaults, a right-click deletes the point;
// its screenshot is saved beside the first as tf-editor.png.
// Window/level: a right-drag and a Shift+drag change the window (the
// frame, the address, the readout in the file's values, the colour bar),
// and the shared link opens the same PNG. Keyboard: arrows orbit, + zooms,
// Shift+arrows move the level. The TF saved as JSON and loaded again draws
// the same PNG; the PNG download is as large as the server's --max-pixels
// allows. A CT volume opens with a CT preset. Adaptive quality: against
// SLOW_URL (one thread, a large volume) the drag frames' scale drops
// where frames miss the target and the resting frame is full size; at a
// low target it rises to full size.
// Prints one line per check and "N passed, N failed"; exits 1 on failure.
import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { chromium } from 'playwright-core';

const [url, shot, slowUrl] = process.argv.slice(2);
if (!url || !shot) {
  console.error('usage: node browser.mjs URL SCREENSHOT.png');
  process.exit(2);
}

let passed = 0;
let failed = 0;
function check(name, ok, detail = '') {
  if (ok) passed++;
  else failed++;
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? ': ' + detail : ''}`);
}

const userDataDir = process.env.PROFILE_DIR || `/tmp/cuboid-chromium-${process.pid}`;
const browser = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  args: ['--no-sandbox', '--disable-gpu', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--no-first-run'],
  viewport: { width: 1100, height: 720 },
  timeout: 60000,
  acceptDownloads: true,
  downloadsPath: process.env.DOWNLOADS || undefined,
});
const pageErrors = [];
try {
  const page = browser.pages()[0] || await browser.newPage();
  page.setDefaultTimeout(20000);
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(m.text()); });

  const viewer = () => page.evaluate(() => ({
    frames: window.cuboidViewer.state.frames,
    kinds: { ...window.cuboidViewer.state.kinds },
    last: window.cuboidViewer.last,
    az: window.cuboidViewer.cam.az,
    inFlight: window.cuboidViewer.state.inFlight,
  }));
  const waitFramesOn = (pg, n, pred = 'true') => pg.waitForFunction(
    ([n, pred]) => window.cuboidViewer && window.cuboidViewer.state.frames >= n &&
      !window.cuboidViewer.state.inFlight && (0, eval)(`(v) => ${pred}`)(window.cuboidViewer),
    [n, pred]);
  const waitFrames = (n, pred) => waitFramesOn(page, n, pred);
  // A drag across the view with a button and Shift (or not), from left
  // of the middle (the panel is on the right).
  const dragView = async (pg, dx, dy, { button = 'left', shift = false, steps = 12, pause = 40, during } = {}) => {
    const b = await pg.locator('#view').boundingBox();
    const x0 = b.x + b.width * 0.35, y0 = b.y + b.height / 2;
    if (shift) await pg.keyboard.down('Shift');
    await pg.mouse.move(x0, y0);
    await pg.mouse.down({ button });
    for (let i = 1; i <= steps; i++) {
      await pg.mouse.move(x0 + (dx * i) / steps, y0 + (dy * i) / steps);
      await pg.waitForTimeout(pause);
      if (during && i === steps - 2) await during();
    }
    await pg.mouse.up({ button });
    if (shift) await pg.keyboard.up('Shift');
  };
  const wlOf = (pg) => pg.evaluate(() => ({ ...window.cuboidViewer.wl }));
  // A hash of a canvas's pixels.
  const canvasHash = (pg, id) => pg.evaluate((cid) => {
    const c = document.getElementById(cid);
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let h = 0, ink = 0;
    for (let i = 0; i < d.length; i++) { h = (h * 31 + d[i]) >>> 0; if (i % 4 === 3 && d[i]) ink++; }
    return { h, ink };
  }, id);
  // The numbers of the W/L readout ("W 120 / L 35.5 HU").
  const readout = async (pg) => {
    const t = await pg.textContent('#wl');
    const m = /W (-?[\d.]+) \/ L (-?[\d.]+)/.exec(t);
    return m ? { w: Number(m[1]), l: Number(m[2]), text: t } : { text: t };
  };

  // Count /render requests in flight, to check "at most one at a time".
  await page.addInitScript(() => {
    const orig = window.fetch.bind(window);
    window.__renders = { now: 0, max: 0, total: 0 };
    window.fetch = async (input, init) => {
      const isRender = String(input).startsWith('/render');
      if (isRender) {
        const r = window.__renders;
        r.now++; r.total++; r.max = Math.max(r.max, r.now);
      }
      try { return await orig(input, init); } finally { if (isRender) window.__renders.now--; }
    };
  });
  await page.goto(url);
  await waitFrames(1, "v.last.kind === 'final'");
  let v = await viewer();
  const imgOk = await page.evaluate(() => {
    const i = document.getElementById('frame');
    return i.complete && i.naturalWidth > 0;
  });
  check('first frame shown', v.frames >= 1 && imgOk, `${v.last.w}x${v.last.h} ${v.last.bytes} bytes`);
  const volumes = await page.$$eval('#volume option', (o) => o.map((x) => x.value));
  const presets = await page.$$eval('#tf option', (o) => o.map((x) => x.value));
  check('pickers populated from /volumes and /tf', volumes.length >= 1 && presets.includes('grey'),
    `volumes ${volumes.join(',')}; presets ${presets.join(',')}`);
  // The info line is built from /volumes' fields: a renamed field shows here.
  const info = await page.textContent('#info');
  check('volume info line from /volumes', /^\S+: \d+×\d+×\d+ \w+, \d+×\d+×\d+ bricks of \d+³, [\d.]+ MiB resident$/.test(info), info);
  // Trilinear is the viewer's default: the picker, and the address that
  // the frame request is built from.
  const interp0 = await page.$eval('#interp', (s) => s.value);
  check('trilinear by default', interp0 === 'linear' && new URL(page.url()).searchParams.get('interp') === 'linear',
    `${interp0}; ${page.url().slice(0, 120)}`);
  // The volume's own preset: a uint8 volume without negative values is
  // not a CT, so mri (a CT volume's turn comes below).
  const tf0 = await page.$eval('#tf', (s) => s.value);
  check('the preset is picked from the volume: mri for the uint8 shells', tf0 === 'mri' &&
    new URL(page.url()).searchParams.get('tf') === 'mri', tf0);
  check('adaptive quality targets 20 frames/s by default',
    (await page.$eval('#fps-target', (i) => i.value)) === '20');
  const render0 = await page.textContent('#t-render');
  check('timing panel shows render ms', Number.isFinite(parseFloat(render0)), render0);

  // Drag across the view.
  const before = await viewer();
  const box = await page.locator('#view').boundingBox();
  const cx = box.x + box.width / 2;
  const cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let i = 1; i <= 20; i++) {
    await page.mouse.move(cx + i * 12, cy + i * 3);
    await page.waitForTimeout(30);
  }
  await page.mouse.up();
  await waitFrames(before.frames + 2, "v.last.kind === 'final'");
  v = await viewer();
  check('drag rendered new frames', v.frames > before.frames && v.az !== before.az,
    `${v.frames - before.frames} frames, az ${before.az.toFixed(1)} -> ${v.az.toFixed(1)}`);
  check('small JPEG frames while dragging', v.kinds.drag > before.kinds.drag,
    `${v.kinds.drag - before.kinds.drag} drag frames`);
  check('full-size PNG after release', v.last.kind === 'final' && v.last.w >= before.last.w,
    `${v.last.w}x${v.last.h}`);
  const rtt = await page.textContent('#t-rtt');
  const count = await page.textContent('#frames');
  check('timing panel updated', Number.isFinite(parseFloat(rtt)) && parseInt(count, 10) === v.frames,
    `round trip ${rtt} ms, ${count} frames`);

  const inflight = await page.evaluate(() => window.__renders);
  check('at most one frame request in flight', inflight.max === 1 && inflight.total >= v.frames,
    `max ${inflight.max} of ${inflight.total} requests`);

  // Wheel zoom, then double-click reset.
  const z0 = await page.evaluate(() => window.cuboidViewer.cam.zoom);
  const nz = (await viewer()).frames;
  await page.mouse.move(cx, cy);
  await page.mouse.wheel(0, -400);
  await waitFrames(nz + 1, "v.last.kind === 'final'");
  const z1 = await page.evaluate(() => window.cuboidViewer.cam.zoom);
  check('wheel zooms in', z1 > z0, `zoom ${z0.toFixed(2)} -> ${z1.toFixed(2)}`);
  const nr = (await viewer()).frames;
  await page.mouse.dblclick(cx, cy);
  await waitFrames(nr + 1, "v.last.kind === 'final'");
  const home = await page.evaluate(() => ({ ...window.cuboidViewer.cam }));
  check('double-click resets the camera', home.az === 30 && home.el === 20 && home.zoom === z0,
    JSON.stringify(home));
  // Orientation labels (RAS world): at az 30, el 20 the image's right
  // faces the patient's left, its top superior; every label visible,
  // the right one clear of the timing panel.
  const labels = await page.evaluate(() => {
    const box = (id) => document.getElementById(id).getBoundingClientRect();
    const p = box('panel'), r = box('or-r');
    const t = (id) => document.getElementById(id).textContent;
    return { r: t('or-r'), l: t('or-l'), t: t('or-t'), b: t('or-b'),
      clear: r.width > 0 && r.right <= p.left };
  });
  check('orientation labels at az 30, el 20: L right, R left, S top, I bottom, clear of the panel',
    labels.r === 'L' && labels.l === 'R' && labels.t === 'S' && labels.b === 'I' && labels.clear,
    JSON.stringify(labels));

  // Switch the traversal.
  for (const algo of ['pixel', 'tiled']) {
    const n = (await viewer()).frames;
    await page.selectOption('#algo', algo);
    await waitFrames(n + 1, `v.last.algo === '${algo}'`);
    v = await viewer();
    const legend = await page.textContent('#legend');
    check(`switch to ${algo}`, v.last.algo === algo && legend.includes(algo),
      `render ${v.last.timing.render} ms; legend "${legend}"`);
  }
  await page.selectOption('#algo', 'cuboid');
  await page.selectOption('#interp', 'linear');
  await waitFrames((await viewer()).frames + 1, "v.last.algo === 'cuboid'");

  // Empty-space skipping: on, the panel shows the share of samples jumped
  // over; off, none.
  for (const [skip, want] of [['1', (x) => x > 0], ['0', (x) => x === 0]]) {
    const n = (await viewer()).frames;
    await page.selectOption('#skip', skip);
    await waitFrames(n + 1, `v.last.skip === '${skip}' && v.last.kind === 'final'`);
    v = await viewer();
    const shown = await page.textContent('#t-skipped');
    check(`skip=${skip} shows the samples skipped`,
      want(v.last.skippedShare) && shown.includes('%'), `"${shown}"`);
  }
  await page.selectOption('#skip', 'auto');
  await waitFrames((await viewer()).frames + 1, "v.last.skip === 'auto'");

  // Blend modes: each one's final frame is its own picture (a different
  // PNG from the composite one), and back to composite gives that again.
  const pngOn = (pg) => pg.evaluate(async () => {
    const r = await fetch(document.getElementById('frame').src);
    const b = new Uint8Array(await r.arrayBuffer());
    let h = 0;
    for (const x of b) h = (h * 31 + x) >>> 0;
    return `${b.length}:${h}`;
  });
  const pngOf = () => pngOn(page);
  await waitFrames(0, "v.last.kind === 'final'");
  const composite = await pngOf();
  const seen = new Set([composite]);
  for (const blend of ['mip', 'minip', 'average', 'iso', 'composite']) {
    const n = (await viewer()).frames;
    await page.selectOption('#blend', blend);
    await waitFrames(n + 1, `v.last.blend === '${blend}' && v.last.kind === 'final'`);
    const png = await pngOf();
    if (blend === 'composite') {
      check('blend back to composite gives its picture again', png === composite, png);
    } else {
      check(`blend ${blend} draws its own picture`, !seen.has(png), png);
      seen.add(png);
    }
  }

  // The iso slider: with blend=iso its value is the request's iso, and
  // another value draws another surface.
  {
    let n = (await viewer()).frames;
    await page.selectOption('#blend', 'iso');
    await waitFrames(n + 1, "v.last.blend === 'iso' && v.last.iso === 128 && v.last.kind === 'final'");
    const at128 = await pngOf();
    n = (await viewer()).frames;
    await page.evaluate(() => {
      const s = document.getElementById('iso');
      s.value = '60';
      s.dispatchEvent(new Event('input'));
    });
    await waitFrames(n + 1, "v.last.iso === 60 && v.last.kind === 'final'");
    const at60 = await pngOf();
    check('iso slider sends its value and draws another surface', at60 !== at128, `${at60} vs ${at128}`);
    n = (await viewer()).frames;
    await page.selectOption('#blend', 'composite');
    await waitFrames(n + 1, "v.last.blend === 'composite' && v.last.kind === 'final'");
  }

  // Shading: the checkbox asks for shade=1 and draws a picture of its
  // own; unchecked gives the composite picture again.
  for (const on of [true, false]) {
    const n = (await viewer()).frames;
    if (on) await page.check('#shade'); else await page.uncheck('#shade');
    await waitFrames(n + 1, `v.last.shade === ${on} && v.last.kind === 'final'`);
    const png = await pngOf();
    if (on) {
      check('shade draws its own picture', !seen.has(png), png);
      seen.add(png);
    } else {
      check('shade off gives the composite picture again', png === composite, png);
    }
  }

  // Edges: the slider asks for gradient opacity from 0 to its value and
  // draws a picture of its own; 0 gives the composite picture again.
  for (const value of [20, 0]) {
    const n = (await viewer()).frames;
    await page.evaluate((v) => {
      const s = document.getElementById('edges');
      s.value = String(v);
      s.dispatchEvent(new Event('input'));
    }, value);
    await waitFrames(n + 1, `v.last.edges === ${value} && v.last.kind === 'final'`);
    const png = await pngOf();
    const url = (await viewer()).last.url;
    if (value) {
      check('edges asks for grad_opacity', /grad_opacity=0%2C20(&|$)/.test(url), url);
      check('edges draws its own picture', !seen.has(png), png);
      seen.add(png);
    } else {
      check('edges 0 asks for no gradient opacity', !url.includes('grad_opacity'), url);
      check('edges 0 gives the composite picture again', png === composite, png);
    }
  }

  // Crop: the x slider down to half asks for a box in voxels and draws
  // a picture of its own; "all" asks for the whole volume again.
  {
    const n = (await viewer()).frames;
    await page.evaluate(() => {
      const s = document.getElementById('crop-x1');
      s.value = '50';
      s.dispatchEvent(new Event('input'));
    });
    await waitFrames(n + 1, "v.last.crop && v.last.kind === 'final'");
    v = await viewer();
    const dims = await page.evaluate(() => window.cuboidViewer.state.volumes
      .find((x) => x.name === document.getElementById('volume').value).dims);
    const want = `0,${Math.ceil(dims[0] / 2)},0,${dims[1]},0,${dims[2]}`;
    const cropped = await pngOf();
    check('crop slider sends the voxel box', v.last.crop === want, `${v.last.crop}, want ${want}`);
    check('crop draws its own picture', !seen.has(cropped), cropped);
    const m = (await viewer()).frames;
    await page.click('#crop-reset');
    await waitFrames(m + 1, "v.last.crop === null && v.last.kind === 'final'");
    check('crop "all" gives the whole volume again', (await pngOf()) === composite, 'same PNG');
  }

  // The transfer-function editor, over the histogram of the volume.
  {
    const hist = await page.evaluate(async () => {
      const name = document.getElementById('volume').value;
      const r = await fetch(`/volumes/${encodeURIComponent(name)}/histogram`);
      const v = window.cuboidViewer.state.volumes.find((x) => x.name === name);
      return { status: r.status, doc: await r.json(), dims: v.dims };
    });
    const total = hist.doc.bins ? hist.doc.bins.reduce((a, b) => a + b, 0) : -1;
    check('histogram of the volume: 256 bins, one count per voxel',
      hist.status === 200 && hist.doc.bins.length === 256 && total === hist.dims[0] * hist.dims[1] * hist.dims[2],
      `${hist.status}, ${total} voxels counted`);

    await waitFrames(0, "v.last.kind === 'final'");
    const png0 = await pngOf();
    const url0 = page.url();
    const pts0 = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const preset = await page.$eval('#tf', (s) => s.value);
    // Canvas position of value v, opacity a (tf-editor.js: PAD 7, STRIP 8).
    // The box is measured again at every move: the panel may reflow while
    // frames arrive (a longer timing line), and a user aims at what is
    // on the screen now.
    let cb = await page.locator('#tf-canvas').boundingBox();
    const at = (val, a) => [cb.x + 7 + (val / 255) * (cb.width - 14), cb.y + 7 + (1 - a) * (cb.height - 22)];
    const before = await viewer();
    // 110: not a point of any preset (a click on one would drag it)
    let [x, y] = at(110, 0.2);
    await page.mouse.move(x, y);
    await page.mouse.down();
    for (let i = 1; i <= 10; i++) {
      cb = await page.locator('#tf-canvas').boundingBox();
      [x, y] = at(110 + i * 3, 0.2 + i * 0.06);
      await page.mouse.move(x, y);
      await page.waitForTimeout(40);
    }
    await page.mouse.up();
    await waitFrames(before.frames + 2, "v.last.kind === 'final'");
    v = await viewer();
    const pts1 = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const added = pts1.filter((p) => !pts0.some((q) => q[0] === p[0] && q[4] === p[4]));
    check('a click on the curve adds a point and the drag moves it',
      pts1.length === pts0.length + 1 && added.length === 1 &&
      Math.abs(added[0][0] - 140) <= 1 && Math.abs(added[0][4] - 0.8) < 0.02,
      JSON.stringify(added));
    check('dragging a point renders drag frames, then the resting PNG',
      v.kinds.drag > before.kinds.drag && v.last.kind === 'final',
      `${v.kinds.drag - before.kinds.drag} drag frames`);
    const png1 = await pngOf();
    check('the edited curve draws another picture', png1 !== png0, `${png0} -> ${png1}`);
    const inflight = await page.evaluate(() => window.__renders);
    check('at most one frame request in flight while a point is dragged', inflight.max === 1,
      `max ${inflight.max} of ${inflight.total} requests`);
    const tfSent = v.last.tf;
    check('the frame was asked for with the curve as a custom TF',
      tfSent.split(';').length === pts1.length && tfSent.startsWith(`${pts1[0][0]}:`) &&
      (await page.$eval('#tf', (s) => s.value)) === 'custom', tfSent);
    const url1 = page.url();
    check('the edit is in the address', url1 !== url0 && new URL(url1).searchParams.get('tf') === tfSent,
      url1.slice(0, 160));

    // Window/level: a right-drag (left: a narrower window, down: a
    // higher level), drag frames while it moves, the PNG at rest.
    const bar0 = await canvasHash(page, 'colorbar');
    const wl0 = await wlOf(page);
    const bw = await viewer();
    await dragView(page, -120, 60, { button: 'right' });
    await waitFrames(bw.frames + 2, "v.last.kind === 'final'");
    const vw = await viewer();
    const wl1 = await wlOf(page);
    const qw = new URL(page.url()).searchParams;
    const pngW = await pngOf();
    check('right-drag sets a window/level, with drag frames, then the PNG, the camera kept',
      wl0.width === 0 && wl1.width > 1 && wl1.width < 255 && wl1.level > 127.5 &&
      vw.kinds.drag > bw.kinds.drag && vw.last.kind === 'final' && vw.az === bw.az && vw.last.wl !== null,
      `${JSON.stringify(wl0)} -> ${JSON.stringify(wl1)}, ${vw.kinds.drag - bw.kinds.drag} drag frames`);
    check('the window is in the address and the frame request',
      qw.get('wl_width') === wl1.width.toFixed(2) && qw.get('wl_level') === wl1.level.toFixed(2) &&
      vw.last.url.includes(`wl_width=${wl1.width.toFixed(2)}`) && vw.last.url.includes(`wl_level=${wl1.level.toFixed(2)}`),
      vw.last.url.slice(-120));
    check('the window draws another picture', pngW !== png1, `${png1} -> ${pngW}`);
    // The readout in the file's values: the histogram's source mapping.
    const src = hist.doc.source;
    const ro = await readout(page);
    const wantW = (wl1.width * (src.hi - src.lo)) / 255, wantL = src.lo + (wl1.level / 255) * (src.hi - src.lo);
    check('the W/L readout is in the file\'s values', Math.abs(ro.w - wantW) <= 0.5 && Math.abs(ro.l - wantL) <= 0.5,
      `"${ro.text}", want W ${wantW.toFixed(1)} / L ${wantL.toFixed(1)}`);
    const bar1 = await canvasHash(page, 'colorbar');
    check('the colour bar is drawn and follows the window', bar0.ink > 1000 && bar1.ink > 1000 && bar1.h !== bar0.h,
      `${JSON.stringify(bar0)} -> ${JSON.stringify(bar1)}`);
    const bs = await viewer();
    await dragView(page, 60, 0, { shift: true });
    await waitFrames(bs.frames + 2, "v.last.kind === 'final'");
    const wl2 = await wlOf(page);
    const vs = await viewer();
    check('Shift+drag moves the window too, not the camera', wl2.width > wl1.width && vs.az === bs.az &&
      new URL(page.url()).searchParams.get('wl_width') === wl2.width.toFixed(2),
      `${wl1.width.toFixed(2)} -> ${wl2.width.toFixed(2)}`);

    // More of the view: a zoom (not a round number) and shading.
    let n = (await viewer()).frames;
    await page.mouse.move(box.x + 200, box.y + box.height / 2);
    await page.mouse.wheel(0, -130);
    await waitFrames(n + 1, "v.last.kind === 'final'");
    n = (await viewer()).frames;
    await page.check('#shade');
    await waitFrames(n + 1, "v.last.shade === true && v.last.kind === 'final'");
    const pngView = await pngOf();
    const link = page.url();
    const q = new URL(link).searchParams;
    check('the address holds the view', q.get('shade') === '1' && q.get('tf') === tfSent && q.has('wl_width') &&
      Number(q.get('zoom')) !== 1.2 && q.get('interp') === 'linear' && q.has('az') && q.has('volume'),
      link.slice(0, 200));

    // A fresh page at that address: the same PNG, byte for byte.
    const fresh = await browser.newPage();
    fresh.on('pageerror', (e) => pageErrors.push('fresh page: ' + String(e)));
    await fresh.goto(link);
    await waitFramesOn(fresh, 1, "v.last.kind === 'final' && !v.state.dirty");
    const pngFresh = await pngOn(fresh);
    const freshState = await fresh.evaluate(() => ({
      tf: document.getElementById('tf').value, shade: document.getElementById('shade').checked,
      url: location.href, points: window.cuboidViewer.tfPoints().length,
      wl: { ...window.cuboidViewer.wl }, request: window.cuboidViewer.last.url,
    }));
    const viewRequest = (await viewer()).last.url;
    check('a fresh page at the link asks the server for the same frame and gets the same PNG',
      pngFresh === pngView && freshState.points === pts1.length &&
      freshState.tf === 'custom' && freshState.shade && freshState.request === viewRequest &&
      freshState.wl.width.toFixed(2) === wl2.width.toFixed(2) && freshState.wl.level.toFixed(2) === wl2.level.toFixed(2),
      `${pngView} vs ${pngFresh}; ${JSON.stringify(freshState).slice(0, 160)}`);
    await fresh.close();

    // A mangled link opens the default view, not an error.
    const mangled = await browser.newPage();
    mangled.on('pageerror', (e) => pageErrors.push('mangled link: ' + String(e)));
    const warned = [];
    mangled.on('console', (m) => { if (m.type() === 'warning') warned.push(m.text()); });
    await mangled.goto(new URL('/?volume=nope&az=abc&el=1e999&tf=9:bad&crop=1,2', link).href);
    await waitFramesOn(mangled, 1, "v.last.kind === 'final'");
    const mstate = await mangled.evaluate(() => ({
      tf: document.getElementById('tf').value, cam: { ...window.cuboidViewer.cam },
      volume: document.getElementById('volume').value, crop: window.cuboidViewer.last.crop,
    }));
    check('a mangled link falls back to the defaults', mstate.tf === preset && mstate.cam.az === 30 &&
      mstate.cam.el === 20 && mstate.crop === null && mstate.volume === volumes[0] &&
      warned.some((w) => w.includes("volume 'nope'") && w.includes('tf')),
      `${JSON.stringify(mstate)}; ${warned.join(' | ')}`);
    await mangled.close();

    await page.screenshot({ path: join(dirname(shot), 'tf-editor.png') });

    // Copy link: the address, as it is now.
    await page.click('#copy-link');
    await page.waitForFunction(() => window.cuboidViewer.copied !== undefined);
    const copied = await page.evaluate(() => window.cuboidViewer.copied);
    check('copy link copies the view\'s address', copied === page.url() && copied === link, copied.slice(0, 120));

    // Right-click deletes the point again.
    n = (await viewer()).frames;
    const p = added[0];
    cb = await page.locator('#tf-canvas').boundingBox();
    [x, y] = at(p[0], p[4]);
    await page.mouse.click(x, y, { button: 'right' });
    await waitFrames(n + 1, "v.last.kind === 'final'");
    const pts2 = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const png2 = await pngOf();
    check('right-click deletes the point', pts2.length === pts0.length &&
      JSON.stringify(pts2) === JSON.stringify(pts0) && png2 !== pngView, `${pts2.length} points`);

    // The preset again: its points, and the picture they drew as a
    // custom TF (the same TF by name or by points).
    n = (await viewer()).frames;
    await page.selectOption('#tf', preset);
    await waitFrames(n + 1, `v.last.tf === '${preset}' && v.last.kind === 'final'`);
    const pts3 = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const png3 = await pngOf();
    check('picking the preset again starts from its points and draws their picture',
      JSON.stringify(pts3) === JSON.stringify(pts0) && png3 === png2, `${pts3.length} points, ${png3}`);
    // Unshaded, for what follows.
    n = (await viewer()).frames;
    await page.uncheck('#shade');
    await waitFrames(n + 1, "v.last.shade === false && v.last.kind === 'final'");
  }

  // The TF as a file: saved (points and window), something else picked,
  // loaded again: the same curve, window and PNG.
  {
    let n = (await viewer()).frames;
    const cb = await page.locator('#tf-canvas').boundingBox();
    // a click at value 200, opacity 0.6 adds a point (a custom curve)
    await page.mouse.click(cb.x + 7 + (200 / 255) * (cb.width - 14), cb.y + 7 + 0.4 * (cb.height - 22));
    await waitFrames(n + 1, "v.last.kind === 'final' && v.last.tf.includes('200:')");
    const ptsS = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const wlS = await wlOf(page);
    const pngS = await pngOf();
    const [dl] = await Promise.all([page.waitForEvent('download'), page.click('#tf-save')]);
    const savedPath = await dl.path();
    const doc = JSON.parse(readFileSync(savedPath, 'utf8'));
    const specS = (await viewer()).last.tf;
    check('Save TF downloads the points (as sent to the server) and the window as JSON',
      dl.suggestedFilename() === 'cuboid-tf-custom.json' && doc.spec === specS && doc.points.length === ptsS.length &&
      doc.points.every((p, i) => p.every((x, k) => Math.abs(x - ptsS[i][k]) < 1e-4)) &&
      doc.window && doc.window.width === wlS.width && doc.window.level === wlS.level && wlS.width > 0,
      `${dl.suggestedFilename()}: ${JSON.stringify(doc).slice(0, 140)}`);
    n = (await viewer()).frames;
    await page.selectOption('#tf', 'rainbow');
    await waitFrames(n + 1, "v.last.tf === 'rainbow' && v.last.kind === 'final'");
    await page.focus('#view');
    n = (await viewer()).frames;
    await page.keyboard.press('w');
    await waitFrames(n + 1, "v.last.wl === null && v.last.kind === 'final'");
    const pngOther = await pngOf();
    n = (await viewer()).frames;
    await page.setInputFiles('#tf-file', savedPath);
    await waitFrames(n + 1, "v.loadedTf && v.last.wl !== null && v.last.kind === 'final'");
    const ptsL = await page.evaluate(() => window.cuboidViewer.tfPoints());
    const wlL = await wlOf(page);
    const pngL = await pngOf();
    check('Load TF restores the curve and the window: the same PNG as when saved',
      JSON.stringify(ptsL) === JSON.stringify(doc.points) && wlL.width === wlS.width && wlL.level === wlS.level &&
      pngL === pngS && pngOther !== pngS && (await page.$eval('#tf', (x) => x.value)) === 'custom',
      `${pngS} -> ${pngOther} -> ${pngL}`);
    // A file the server would refuse: an error in the page, the curve kept.
    await page.setInputFiles('#tf-file', { name: 'bad.json', mimeType: 'application/json',
      buffer: Buffer.from(JSON.stringify({ points: [[300, 0, 0, 0, 1]] })) });
    await page.waitForSelector('#error:not([hidden])');
    const bad = await page.textContent('#error');
    check('a bad TF file is refused with a message, the curve kept', bad.includes('bad.json') &&
      JSON.stringify(await page.evaluate(() => window.cuboidViewer.tfPoints())) === JSON.stringify(ptsL), bad);
  }

  // The keyboard: arrows orbit, + zooms, Shift+arrows move the level, W
  // and R reset the window and the camera; the PNG follows at rest.
  {
    await page.focus('#view');
    const k0 = await page.evaluate(() => ({ cam: { ...window.cuboidViewer.cam }, wl: { ...window.cuboidViewer.wl } }));
    let n = (await viewer()).frames;
    await page.keyboard.press('ArrowLeft');
    await page.keyboard.press('ArrowUp');
    await page.keyboard.press('+');
    await page.keyboard.press('Shift+ArrowDown');
    await waitFrames(n + 1, "v.last.kind === 'final'");
    const k1 = await page.evaluate(() => ({ cam: { ...window.cuboidViewer.cam }, wl: { ...window.cuboidViewer.wl } }));
    const wantAz = (((k0.cam.az - 5) % 360) + 540) % 360 - 180;
    check('keys: arrows orbit, + zooms, Shift+arrows move the level',
      Math.abs(k1.cam.az - wantAz) < 1e-9 && k1.cam.el === Math.min(89, k0.cam.el + 5) &&
      Math.abs(k1.cam.zoom - k0.cam.zoom * 1.1) < 1e-9 && k1.wl.level > k0.wl.level && k1.wl.width === k0.wl.width &&
      (await page.evaluate(() => document.getElementById('error').hidden)),
      `${JSON.stringify(k0)} -> ${JSON.stringify(k1)}`);
    n = (await viewer()).frames;
    await page.keyboard.press('w');
    await page.keyboard.press('r');
    await waitFrames(n + 1, "v.last.kind === 'final' && v.last.wl === null && v.cam.az === 30");
    const k2 = await page.evaluate(() => ({ cam: { ...window.cuboidViewer.cam }, wl: { ...window.cuboidViewer.wl } }));
    check('W resets the window, R the camera', k2.wl.width === 0 && k2.cam.az === 30 && k2.cam.el === 20 &&
      !new URL(page.url()).searchParams.has('wl_width'), JSON.stringify(k2));
  }

  // The PNG download: the resting frame's view, as large as the server's
  // --max-pixels (1500000 in browser.sh, which /volumes reports) allows.
  {
    const fr = (await viewer()).last;
    const [dp] = await Promise.all([page.waitForEvent('download', { timeout: 60000 }), page.click('#download')]);
    const buf = readFileSync(await dp.path());
    const magic = Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
    const W = buf.readUInt32BE(16), H = buf.readUInt32BE(20);
    const maxPixels = await page.evaluate(() => window.cuboidViewer.state.maxPixels);
    check('Download PNG: the view at full resolution, up to the server\'s --max-pixels',
      buf.subarray(0, 8).equals(magic) && maxPixels === 1500000 && W * H <= maxPixels && W * H > 0.98 * maxPixels &&
      W > fr.w && Math.abs(W / H - fr.w / fr.h) < 0.01 && dp.suggestedFilename() === `cuboid-shells-${W}x${H}.png`,
      `${dp.suggestedFilename()}: ${W}x${H} (${W * H} of ${maxPixels} pixels), view ${fr.w}x${fr.h}, ${buf.length} bytes`);
  }

  // A CT volume (int16, Hounsfield units) opens with a CT preset, and
  // its window/level reads in its values.
  {
    const ct = await browser.newPage();
    ct.on('pageerror', (e) => pageErrors.push('ct page: ' + String(e)));
    await ct.goto(new URL('/?volume=torso', url).href);
    await waitFramesOn(ct, 1, "v.last.kind === 'final'");
    const tfCt = await ct.$eval('#tf', (x) => x.value);
    await ct.focus('#view');
    await ct.keyboard.press('Shift+ArrowLeft');
    await waitFramesOn(ct, 2, "v.last.kind === 'final' && v.last.wl !== null");
    const srcCt = await ct.evaluate(async () => (await (await fetch('/volumes/torso/histogram')).json()).source);
    const wlCt = await wlOf(ct);
    const roCt = await readout(ct);
    const wantL = srcCt.lo + (wlCt.level / 255) * (srcCt.hi - srcCt.lo);
    const wantW = (wlCt.width * (srcCt.hi - srcCt.lo)) / 255;
    check('a CT volume gets the ct-bone preset and a readout in its values (HU)',
      tfCt === 'ct-bone' && srcCt.lo < -200 && Math.abs(roCt.l - wantL) <= 0.5 && Math.abs(roCt.w - wantW) <= 0.5,
      `${tfCt}; source ${srcCt.lo}..${srcCt.hi}; "${roCt.text}"`);
    await ct.close();
  }

  // Adaptive quality, up: at a target of 1 frame/s every drag frame is
  // early, and the scale grows to full size.
  {
    await page.fill('#fps-target', '1');
    await page.evaluate(() => { window.cuboidViewer.state.adapt.scale = 0.25; window.cuboidViewer.state.dragLog.length = 0; });
    const n = (await viewer()).frames;
    await dragView(page, 150, 20, { steps: 14, pause: 60 });
    await waitFrames(n + 2, "v.last.kind === 'final'");
    const log = await page.evaluate(() => window.cuboidViewer.state.dragLog);
    const grew = log.some((e, i) => i + 1 < log.length && e.rtt < e.target && log[i + 1].scale > e.scale);
    check('adaptive quality: drag frames faster than the target grow the scale to full size',
      log.length >= 2 && log[0].scale === 0.25 && grew && Math.max(...log.map((e) => e.scale)) === 1,
      log.map((e) => `${e.scale}@${e.rtt.toFixed(0)}ms`).join(' '));
    await page.fill('#fps-target', '20');
  }

  // Adaptive quality, down: a server on one thread with a 192^3 haze
  // (browser.sh) is slower than 30 frames/s at half size; the scale drops after a
  // frame that missed the target, the panel says the scale served, and
  // at rest the frame is the full-size PNG again.
  if (slowUrl) {
    const slow = await browser.newPage();
    slow.setDefaultTimeout(60000);
    slow.on('pageerror', (e) => pageErrors.push('slow page: ' + String(e)));
    await slow.goto(slowUrl);
    await waitFramesOn(slow, 1, "v.last.kind === 'final'");
    await slow.fill('#fps-target', '30');
    const full = await slow.evaluate(() => ({ ...window.cuboidViewer.last, frames: window.cuboidViewer.state.frames }));
    let during = '';
    await dragView(slow, 200, 40, { steps: 30, pause: 80, during: async () => { during = await slow.textContent('#t-scale'); } });
    await waitFramesOn(slow, full.frames + 2, "v.last.kind === 'final'");
    const sv = await slow.evaluate(() => ({ last: window.cuboidViewer.last, log: window.cuboidViewer.state.dragLog }));
    const log = sv.log;
    const dropped = log.some((e, i) => i + 1 < log.length && e.rtt > e.target &&
      (log[i + 1].scale < e.scale || log[i + 1].step > e.step));
    const minScale = Math.min(...log.map((e) => e.scale));
    check('adaptive quality: slow drag frames drop the scale', log.length >= 2 && dropped && minScale < 0.5 &&
      /^0\.\d\d×/.test(during), `panel "${during}"; ` + log.map((e) => `${e.scale}${e.step > 1 ? 's' + e.step : ''}@${e.rtt.toFixed(0)}ms`).join(' '));
    check('adaptive quality: at rest the full-size PNG again', sv.last.kind === 'final' && sv.last.scale === 1 &&
      sv.last.step === 1 && sv.last.w === full.w && sv.last.h === full.h && !sv.last.url.includes('step=') &&
      (await slow.textContent('#t-scale')) === '1.00×', `${sv.last.w}x${sv.last.h}, ${sv.last.url.slice(-60)}`);
    await slow.close();
  } else {
    check('adaptive quality against a slow server', false, 'no SLOW_URL given');
  }

  // A server error must be shown, not swallowed.
  await page.evaluate(() => {
    const s = document.getElementById('volume');
    const o = document.createElement('option');
    o.value = 'no-such-volume';
    o.textContent = 'no-such-volume';
    s.appendChild(o);
    s.value = 'no-such-volume';
    s.dispatchEvent(new Event('change'));
  });
  await page.waitForSelector('#error:not([hidden])');
  const errText = await page.textContent('#error');
  check('server error shown', errText.includes('404') && errText.includes('no-such-volume'), errText);
  // Only a good frame counts (viewer.js: show() runs on 2xx only, right
  // after hideError()): the error must be hidden and a new frame shown.
  const nBad = (await viewer()).frames;
  await page.selectOption('#volume', volumes[0]);
  await page.waitForSelector('#error', { state: 'hidden' });
  await waitFrames(nBad + 1, "v.last.kind === 'final'");
  v = await viewer();
  const cleared = await page.evaluate(() => ({
    hidden: document.getElementById('error').hidden,
    width: document.getElementById('frame').naturalWidth,
    volume: document.getElementById('volume').value,
  }));
  check('error cleared by the next good frame',
    cleared.hidden && v.frames > nBad && cleared.width > 0 && cleared.volume === volumes[0],
    `${v.frames - nBad} good frames of ${cleared.volume} since the error, image ${cleared.width} px wide`);

  // Orbit: a continuous spin.
  const o0 = await viewer();
  await page.click('#orbit');
  await page.waitForFunction((n) => window.cuboidViewer.state.kinds.orbit >= n, o0.kinds.orbit + 5);
  await page.click('#orbit');
  await waitFrames(0, "v.last.kind === 'final'");
  v = await viewer();
  check('orbit spins the camera', v.kinds.orbit >= o0.kinds.orbit + 5 && v.az !== o0.az,
    `${v.kinds.orbit - o0.kinds.orbit} orbit frames, fps ${v.last.fps.toFixed(1)}`);

  await page.screenshot({ path: shot });
  // A PNG of the page, not an empty or truncated file.
  const png = readFileSync(shot);
  const magic = Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
  check('screenshot saved', png.length > 1000 && png.subarray(0, 8).equals(magic) &&
    png.readUInt32BE(16) === 1100 && png.readUInt32BE(20) === 720,
    `${shot}: ${png.length} bytes, ${png.readUInt32BE(16)}x${png.readUInt32BE(20)}`);
  check('no page errors', pageErrors.filter((e) => !e.includes('404')).length === 0,
    pageErrors.join(' | '));
} catch (e) {
  check('browser test ran to the end', false, e.stack || String(e));
} finally {
  await browser.close();
}
console.log(`${passed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);

// browser.mjs - end-to-end test of the viewer: Debian's chromium driven by
// playwright-core against a running cuboidd.
//
//   node browser.mjs URL SCREENSHOT.png
//
// Checks: the page loads and shows a frame; a drag produces new frames
// (small JPEGs while dragging, a full-size PNG after release) and the
// timing panel updates; switching the traversal renders with it; a server
// error is shown in the page; orbit spins; a screenshot is saved.
// The transfer-function editor: a point added and dragged changes the
// frame and the address, a fresh page at that address draws the same PNG,
// a mangled address opens the defaults, a right-click deletes the point;
// its screenshot is saved beside the first as tf-editor.png.
// Prints one line per check and "N passed, N failed"; exits 1 on failure.
import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { chromium } from 'playwright-core';

const [url, shot] = process.argv.slice(2);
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
    const cb = await page.locator('#tf-canvas').boundingBox();
    const at = (val, a) => [cb.x + 7 + (val / 255) * (cb.width - 14), cb.y + 7 + (1 - a) * (cb.height - 22)];
    const before = await viewer();
    let [x, y] = at(150, 0.2);
    await page.mouse.move(x, y);
    await page.mouse.down();
    for (let i = 1; i <= 10; i++) {
      [x, y] = at(150 + i * 3, 0.2 + i * 0.06);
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
      Math.abs(added[0][0] - 180) <= 1 && Math.abs(added[0][4] - 0.8) < 0.02,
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
    check('the address holds the view', q.get('shade') === '1' && q.get('tf') === tfSent &&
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
    }));
    check('a fresh page at the link renders the same PNG', pngFresh === pngView && freshState.points === pts1.length &&
      freshState.tf === 'custom' && freshState.shade,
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

// tf-editor.js - the transfer-function editor of the viewer: a canvas
// with the volume's histogram (log scale) behind an opacity curve of
// control points. Plain JavaScript, no build step; viewer.js drives it.
//
// The curve is the server's custom TF (src/tf.c, docs/SERVER.md):
// "V:R,G,B,A;..." with V in 0..255 strictly increasing and R, G, B, A in
// 0..1. The editor changes positions and opacities only; a point's colour
// is the colour of the TF it started from (the preset), interpolated at
// its value, so moving a point along the value axis keeps the preset's
// colouring of the data.
//
// Mouse: click on the curve's area adds a point there, drag moves a point
// (and a new one at once), right-click deletes one (two always stay).
'use strict';

(function () {
  const MAX_POINTS = 64; // CB_TF_MAX_POINTS
  const PAD = 7;         // room for the end points' handles
  const STRIP = 8;       // the colour strip under the curve
  const HIT = 9;         // px from a handle that grabs it

  // Colour at value v of points [[v, r, g, b, a], ...] (sorted): linear
  // between neighbours, the end points' colour beyond them, exact at a
  // point (so a point that has not moved keeps its colour to the bit).
  function colourAt(src, v) {
    if (!src.length) return [1, 1, 1];
    if (v <= src[0][0]) return src[0].slice(1, 4);
    const last = src[src.length - 1];
    if (v >= last[0]) return last.slice(1, 4);
    let i = 0;
    while (src[i + 1][0] < v) i++;
    const a = src[i], b = src[i + 1];
    if (v === a[0]) return a.slice(1, 4);
    if (v === b[0]) return b.slice(1, 4);
    const t = (v - a[0]) / (b[0] - a[0]);
    return [1, 2, 3].map((k) => a[k] * (1 - t) + b[k] * t);
  }

  // The shortest text of x to 4 decimals: what a spec (and a link) needs,
  // and stable when read back and written again.
  function num(x) {
    return String(+x.toFixed(4));
  }

  // Points [[v, r, g, b, a]] as a custom spec.
  function formatSpec(points) {
    return points.map((p) => `${num(p[0])}:${num(p[1])},${num(p[2])},${num(p[3])},${num(p[4])}`).join(';');
  }

  // A custom spec as points, or null when it is not one the server takes
  // (the same rules, checked here so a bad link falls back to a preset
  // instead of asking the server for an error).
  function parseSpec(spec) {
    if (typeof spec !== 'string' || !spec.includes(':')) return null;
    const parts = spec.split(';');
    if (parts.length < 1 || parts.length > MAX_POINTS) return null;
    const out = [];
    for (const part of parts) {
      const m = /^([0-9]+(?:\.[0-9]+)?):(.*)$/.exec(part.trim());
      if (!m) return null;
      const c = m[2].split(',');
      if (c.length !== 4) return null;
      const p = [Number(m[1]), ...c.map((x) => (/^\s*[0-9]+(?:\.[0-9]+)?\s*$/.test(x) ? Number(x) : NaN))];
      if (!(p[0] >= 0 && p[0] <= 255) || p.slice(1).some((x) => !(x >= 0 && x <= 1))) return null;
      if (out.length && !(p[0] > out[out.length - 1][0])) return null;
      out.push(p);
    }
    return out;
  }

  // Binds an editor to canvas. onChange(interactive) is called after every
  // change of the curve: true while a drag goes on, false when it ends.
  function create(canvas, onChange) {
    const ed = {
      points: [],  // [[v, r, g, b, a]], sorted by v
      colours: [], // where new and moved points take their colour
      bins: null,  // the volume's histogram, or null
      map: null,   // TF value -> the volume's 8-bit value (a window), or null
      drag: -1,    // index of the point being dragged
      moved: false,
    };

    function size() {
      return [canvas.clientWidth || 300, canvas.clientHeight || 110];
    }
    function toCanvas(p) {
      const [w, h] = size();
      return [PAD + (p[0] / 255) * (w - 2 * PAD), PAD + (1 - p[4]) * (h - 2 * PAD - STRIP)];
    }
    function fromEvent(e) {
      const r = canvas.getBoundingClientRect();
      const [w, h] = size();
      const x = e.clientX - r.left, y = e.clientY - r.top;
      const v = ((x - PAD) / (w - 2 * PAD)) * 255;
      const a = 1 - (y - PAD) / (h - 2 * PAD - STRIP);
      return [Math.max(0, Math.min(255, v)), Math.max(0, Math.min(1, a)), x, y];
    }
    function hit(x, y) {
      let best = -1, bestD = HIT;
      ed.points.forEach((p, i) => {
        const [px, py] = toCanvas(p);
        const d = Math.hypot(px - x, py - y);
        if (d <= bestD) { best = i; bestD = d; }
      });
      return best;
    }

    function draw() {
      const dpr = window.devicePixelRatio || 1;
      const [w, h] = size();
      if (canvas.width !== Math.round(w * dpr)) {
        canvas.width = Math.round(w * dpr);
        canvas.height = Math.round(h * dpr);
      }
      const g = canvas.getContext('2d');
      g.setTransform(dpr, 0, 0, dpr, 0, 0);
      g.clearRect(0, 0, w, h);
      const iw = w - 2 * PAD, ih = h - 2 * PAD - STRIP;
      // The histogram, log scale: empty space dwarfs everything else in
      // most volumes, and a linear scale would show only that bin.
      // Under a window/level the curve's axis is the TF's: column k
      // shows the bin of the volume value the window puts there.
      if (ed.bins) {
        const max = Math.log1p(Math.max(...ed.bins));
        g.fillStyle = 'rgba(216,222,233,0.22)';
        for (let k = 0; k < 256; k++) {
          const bin = ed.map ? Math.round(ed.map(k)) : k;
          const n = bin >= 0 && bin < 256 ? ed.bins[bin] : 0;
          if (!n || !max) continue;
          const bh = (Math.log1p(n) / max) * ih;
          g.fillRect(PAD + (k / 256) * iw, PAD + ih - bh, Math.max(1, iw / 256), bh);
        }
      }
      // The colour strip: the TF's colour at every value.
      for (let x = 0; x < iw; x++) {
        const c = colourAt(ed.points, (x / (iw - 1)) * 255).map((k) => Math.round(k * 255));
        g.fillStyle = `rgb(${c.join(',')})`;
        g.fillRect(PAD + x, h - PAD - STRIP + 2, 1, STRIP - 2);
      }
      if (!ed.points.length) return;
      // The opacity curve, held flat beyond the end points (as the
      // server's TF holds them).
      const pts = ed.points.map(toCanvas);
      g.beginPath();
      g.moveTo(PAD, pts[0][1]);
      for (const [x, y] of pts) g.lineTo(x, y);
      g.lineTo(PAD + iw, pts[pts.length - 1][1]);
      g.strokeStyle = '#5fb3ff';
      g.lineWidth = 1.5;
      g.stroke();
      g.lineTo(PAD + iw, PAD + ih);
      g.lineTo(PAD, PAD + ih);
      g.closePath();
      g.fillStyle = 'rgba(95,179,255,0.12)';
      g.fill();
      ed.points.forEach((p, i) => {
        const [x, y] = pts[i];
        g.beginPath();
        g.arc(x, y, i === ed.drag ? 6 : 4.5, 0, 2 * Math.PI);
        g.fillStyle = `rgb(${p.slice(1, 4).map((k) => Math.round(k * 255)).join(',')})`;
        g.fill();
        g.strokeStyle = '#fff';
        g.lineWidth = 1.2;
        g.stroke();
      });
    }

    // Moves point i to (v, a), between its neighbours (values stay
    // strictly increasing: the server's rule), its colour the source's
    // at the new value.
    function move(i, v, a) {
      const prev = ed.points[i - 1], next = ed.points[i + 1];
      const lo = prev ? prev[0] + 1 : 0, hi = next ? next[0] - 1 : 255;
      const p = ed.points[i];
      const nv = lo <= hi ? Math.max(lo, Math.min(hi, Math.round(v))) : p[0];
      const na = +a.toFixed(3);
      if (nv === p[0] && na === p[4]) return false;
      const c = nv === p[0] ? p.slice(1, 4) : colourAt(ed.colours, nv);
      ed.points[i] = [nv, ...c, na];
      return true;
    }

    canvas.addEventListener('pointerdown', (e) => {
      if (e.button !== 0) return;
      e.preventDefault();
      const [v, a, x, y] = fromEvent(e);
      let i = hit(x, y);
      ed.moved = false;
      if (i < 0) {
        const rv = Math.round(v);
        // Right above or below a point: that point takes the opacity.
        i = ed.points.findIndex((p) => Math.abs(p[0] - rv) < 1);
        if (i >= 0) {
          ed.moved = move(i, ed.points[i][0], a);
        } else if (ed.points.length < MAX_POINTS) {
          ed.points.push([rv, ...colourAt(ed.colours, rv), +a.toFixed(3)]);
          ed.points.sort((p, q) => p[0] - q[0]);
          i = ed.points.findIndex((p) => p[0] === rv);
          ed.moved = true;
        } else {
          return; // full: CB_TF_MAX_POINTS
        }
      }
      ed.drag = i;
      canvas.setPointerCapture(e.pointerId);
      draw();
      if (ed.moved) onChange(true);
    });
    canvas.addEventListener('pointermove', (e) => {
      if (ed.drag < 0) return;
      const [v, a] = fromEvent(e);
      if (!move(ed.drag, v, a)) return;
      ed.moved = true;
      draw();
      onChange(true);
    });
    function end() {
      if (ed.drag < 0) return;
      ed.drag = -1;
      draw();
      // The resting frame (a PNG) after a drag that changed something.
      if (ed.moved) onChange(false);
      ed.moved = false;
    }
    canvas.addEventListener('pointerup', end);
    canvas.addEventListener('pointercancel', end);
    canvas.addEventListener('contextmenu', (e) => {
      e.preventDefault();
      const [, , x, y] = fromEvent(e);
      const i = hit(x, y);
      if (i < 0 || ed.points.length <= 2) return;
      ed.points.splice(i, 1);
      draw();
      onChange(false);
    });

    return {
      // Starts from points (a preset's, or a link's): they are also where
      // the colours come from.
      set(points) {
        ed.points = points.map((p) => p.slice());
        ed.colours = points.map((p) => p.slice());
        ed.drag = -1;
        draw();
      },
      setHistogram(bins) { ed.bins = bins; draw(); },
      // map(t): the 8-bit volume value at TF value t (window/level), or
      // null for the identity.
      setAxis(map) { ed.map = map; draw(); },
      spec() { return formatSpec(ed.points); },
      points() { return ed.points.map((p) => p.slice()); },
      draw,
    };
  }

  window.cuboidTfEditor = { create, parseSpec, formatSpec, colourAt };
})();

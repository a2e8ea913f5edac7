// The page's driver: loads the wasm engine (pkg/, made by scripts/build-web.sh), opens WebGPU,
// runs the self-check and the network, and draws the results. `window.drnet` holds what the
// browser test (web/test/page.test.mjs) reads; document.body.dataset.state says where it is:
// loading, running, done or error.
import init, { open, infer } from './pkg/drnet_web.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
window.drnet = {};

function status(text) { $('status').textContent = text; }

function fail(err) {
  const msg = String(err && err.message ? err.message : err);
  $('error').textContent = msg;
  $('error').hidden = false;
  status('stopped');
  window.drnet.error = msg;
  document.body.dataset.state = 'error';
}

async function fetchBytes(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`cannot load ${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

function row(key, value) {
  const tr = document.createElement('tr');
  for (const v of [key, value]) {
    const td = document.createElement('td');
    td.textContent = v;
    tr.appendChild(td);
  }
  $('info').appendChild(tr);
}

function draw(canvas, rgba, w, h) {
  canvas.width = w;
  canvas.height = h;
  canvas.getContext('2d').putImageData(new ImageData(rgba, w, h), 0, 0);
}

// ---- point cloud: a z-buffered splat of every valid pixel, turned by dragging
const cloud = { points: null, colours: null, yaw: 0.35, pitch: -0.2, zoom: 1 };

function buildCloud(r) {
  const { width: w, height: h, disparity: d, occlusion: occ, leftRgba } = r;
  const hide = $('hide-occluded').checked;
  const f = w, cx = (w - 1) / 2, cy = (h - 1) / 2;
  const pts = [], cols = [];
  for (let v = 0; v < h; v++) {
    for (let u = 0; u < w; u++) {
      const i = v * w + u;
      const di = d[i];
      if (!(di > 0.5) || (hide && occ && occ[i] > 0.5)) continue;
      const z = f / di;
      pts.push((u - cx) * z / f, (v - cy) * z / f, z);
      cols.push(leftRgba[4 * i], leftRgba[4 * i + 1], leftRgba[4 * i + 2]);
    }
  }
  const p = new Float32Array(pts);
  // centre on the median depth
  const zs = [];
  for (let i = 2; i < p.length; i += 3) zs.push(p[i]);
  zs.sort((a, b) => a - b);
  const zc = zs.length ? zs[zs.length >> 1] : 1;
  for (let i = 2; i < p.length; i += 3) p[i] -= zc;
  cloud.points = p;
  cloud.colours = new Uint8Array(cols);
  cloud.extent = zc;
  renderCloud();
}

function renderCloud() {
  const c = $('cloud'), g = c.getContext('2d');
  const W = c.width, H = c.height;
  const img = g.createImageData(W, H);
  const zbuf = new Float32Array(W * H).fill(Infinity);
  for (let i = 3; i < img.data.length; i += 4) img.data[i] = 255;
  const p = cloud.points;
  if (p) {
    const cy = Math.cos(cloud.yaw), sy = Math.sin(cloud.yaw);
    const cp = Math.cos(cloud.pitch), sp = Math.sin(cloud.pitch);
    const dist = 2.2 * cloud.extent / cloud.zoom, fpx = 0.9 * W;
    for (let k = 0, n = p.length / 3; k < n; k++) {
      const x0 = p[3 * k], y0 = p[3 * k + 1], z0 = p[3 * k + 2];
      const x1 = cy * x0 + sy * z0, z1 = -sy * x0 + cy * z0;
      const y2 = cp * y0 - sp * z1, z2 = sp * y0 + cp * z1 + dist;
      if (z2 <= 1e-3) continue;
      const sx = Math.round(W / 2 + fpx * x1 / z2), syy = Math.round(H / 2 + fpx * y2 / z2);
      for (let oy = 0; oy < 2; oy++) {
        for (let ox = 0; ox < 2; ox++) {
          const X = sx + ox, Y = syy + oy;
          if (X < 0 || Y < 0 || X >= W || Y >= H) continue;
          const j = Y * W + X;
          if (z2 >= zbuf[j]) continue;
          zbuf[j] = z2;
          img.data[4 * j] = cloud.colours[3 * k];
          img.data[4 * j + 1] = cloud.colours[3 * k + 1];
          img.data[4 * j + 2] = cloud.colours[3 * k + 2];
        }
      }
    }
  }
  g.putImageData(img, 0, 0);
}

function wireCloud() {
  const c = $('cloud');
  let drag = null;
  c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY]; c.setPointerCapture(e.pointerId); });
  c.addEventListener('pointerup', () => { drag = null; });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    cloud.yaw += (e.clientX - drag[0]) * 0.01;
    cloud.pitch = Math.max(-1.5, Math.min(1.5, cloud.pitch - (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    renderCloud();
  });
  c.addEventListener('wheel', (e) => {
    e.preventDefault();
    cloud.zoom = Math.max(0.2, Math.min(10, cloud.zoom * Math.exp(-e.deltaY * 0.001)));
    renderCloud();
  }, { passive: false });
  $('hide-occluded').addEventListener('change', () => window.drnet.result && buildCloud(window.drnet.result));
}

// ---- running
async function run(left, right, label) {
  document.body.dataset.state = 'running';
  $('run').disabled = $('sample').disabled = true;
  $('pair').textContent = label;
  status(`running the network on ${label}…`);
  try {
    const r = await infer(left, right);
    window.drnet.result = r;
    draw($('left'), r.leftRgba, r.width, r.height);
    draw($('disparity'), r.disparityRgba, r.width, r.height);
    $('disparity-caption').textContent =
      `disparity (Turbo colour map, ${r.range[0].toFixed(1)} px blue to ${r.range[1].toFixed(1)} px red)`;
    if (r.occlusionRgba) draw($('occlusion'), r.occlusionRgba, r.width, r.height);
    buildCloud(r);
    row(`${label}, ${r.width}x${r.height}`, `network ${r.networkSeconds.toFixed(2)} s (upload, forward, readback); decoding ${(1000 * r.decodeSeconds).toFixed(0)} ms`);
    status(`done: ${label} in ${r.networkSeconds.toFixed(2)} s`);
    document.body.dataset.state = 'done';
  } catch (e) {
    fail(e);
  } finally {
    $('run').disabled = $('sample').disabled = false;
  }
}

async function sample() {
  const l = params.get('left') || 'samples/left.png', r = params.get('right') || 'samples/right.png';
  const label = params.has('left') ? `${l} / ${r}` : 'the bundled sample (Middlebury 2014 Motorcycle)';
  const [lb, rb] = [await fetchBytes(l), await fetchBytes(r)];
  // ?runs=N runs it N times (the first forward compiles the pipelines; scripts/stacks.sh)
  window.drnet.times = [];
  for (let i = 0, n = Math.max(1, Number(params.get('runs') || 1)); i < n; i++) {
    await run(lb, rb, label);
    if (document.body.dataset.state !== 'done') return;
    window.drnet.times.push(window.drnet.result.networkSeconds);
  }
}

async function main() {
  wireCloud();
  if (!navigator.gpu) {
    throw new Error('This browser has no WebGPU (navigator.gpu is missing). Use a browser with WebGPU on: ' +
      'Chrome or Edge 113 or later, Firefox 141 or later on Windows, Safari 26; a page served from a file: URL or a ' +
      'non-local http address has no WebGPU either (serve it from localhost or https).');
  }
  status('loading the engine…');
  await init();
  status('opening WebGPU, checking every kernel against the CPU, loading the weights…');
  const weights = await fetchBytes(params.get('weights') || 'weights/drnet-default.safetensors');
  // ?maxTextureDimension3D=N asks for less than the adapter offers (to see the refusal)
  const lim = params.get('maxTextureDimension3D');
  const info = await open(weights, lim ? Number(lim) : undefined);
  // (wgpu names a browser's adapter by its description, which browsers may leave empty)
  const a = await navigator.gpu.requestAdapter();
  const ai = a && a.info ? [a.info.vendor, a.info.architecture, a.info.description].filter((s) => s).join(' ') : '';
  info.browserAdapter = ai;
  window.drnet.info = info;
  row('adapter', `${info.adapter || ai || 'unnamed'} (WebGPU, ${info.deviceType === 'Cpu' ? 'a fallback (CPU) adapter' : 'GPU'}) in ${navigator.userAgent.match(/(Chrome|Firefox|Safari)\/[\d.]+/)?.[0] || 'this browser'}`);
  row('subgroups', info.subgroups);
  row('limits requested', Object.entries(info.limits).map(([k, v]) => `${k} ${v}`).join(', '));
  row('self-check', info.selfCheck);
  row('weights', `maxdisp ${info.maxdisp}, loaded in ${info.loadSeconds.toFixed(2)} s`);
  $('run').addEventListener('click', async () => {
    const [lf, rf] = [$('left-file').files[0], $('right-file').files[0]];
    if (!lf || !rf) return fail('choose both a left and a right image first');
    $('error').hidden = true;
    await run(new Uint8Array(await lf.arrayBuffer()), new Uint8Array(await rf.arrayBuffer()), `${lf.name} / ${rf.name}`);
  });
  $('sample').addEventListener('click', () => { $('error').hidden = true; sample(); });
  await sample();
}

// a trap in the engine (a Rust panic: its message is in window.drnet.panic) is an uncaught error
// that leaves the awaited promise pending: it stops the page here
window.addEventListener('error', (e) => fail(window.drnet.panic || (e.error && e.error.message) || e.message));
window.addEventListener('unhandledrejection', (e) => fail(window.drnet.panic || e.reason));
main().catch(fail);

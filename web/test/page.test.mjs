// The web page in a real browser: headless Chromium (Debian's, driven by playwright-core)
// loads web/dist from a local server, runs the bundled sample on its WebGPU, and the page's
// disparity must equal the native engine's on the same pair (relative L2 error at most 1e-5,
// the golden tests' bound). Also: a device below the engine's needs gets the engine's
// refusal on the page, and a screenshot of the finished page is kept.
//
//   DRNET_WEB_REFERENCE=left_disp.pfm node --test page.test.mjs   (scripts/test-web.sh sets it up)
//
// DRNET_WEB_DIST (default ../dist), CHROMIUM (default /usr/bin/chromium),
// DRNET_WEB_SCREENSHOT (default ../../target/web/page.png).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, open, serve } from './browser.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const dist = path.resolve(process.env.DRNET_WEB_DIST || path.join(here, '..', 'dist'));
const screenshot = path.resolve(process.env.DRNET_WEB_SCREENSHOT || path.join(here, '..', '..', 'target', 'web', 'page.png'));
const BOUND = 1e-5;
const TIMEOUT_MS = 20 * 60 * 1000;

/** A PFM file (the native engine's `_disp.pfm`) as {width, height, data} rows top first. */
function readPfm(file) {
  const buf = fs.readFileSync(file);
  let pos = 0;
  const token = () => {
    while (/\s/.test(String.fromCharCode(buf[pos]))) pos++;
    const start = pos;
    while (!/\s/.test(String.fromCharCode(buf[pos]))) pos++;
    return buf.toString('latin1', start, pos);
  };
  const kind = token();
  assert.equal(kind, 'Pf', `${file}: not a grey PFM`);
  const width = Number(token()), height = Number(token()), scale = Number(token());
  pos++; // the one whitespace byte before the data
  const little = scale < 0;
  const data = new Float32Array(width * height);
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      const off = pos + 4 * ((height - 1 - y) * width + x); // PFM rows go bottom to top
      data[y * width + x] = little ? buf.readFloatLE(off) : buf.readFloatBE(off);
    }
  }
  return { width, height, data };
}

let server, browser, base;

before(async () => {
  assert.ok(fs.existsSync(path.join(dist, 'pkg', 'drnet_web_bg.wasm')), `${dist} has no built page: run scripts/build-web.sh`);
  server = await serve(dist);
  base = `http://127.0.0.1:${server.address().port}/`;
  browser = await launch();
});

after(async () => {
  await browser?.close();
  server?.close();
});

const load = (query) => open(browser, base, query, () => ['done', 'error'].includes(document.body.dataset.state), TIMEOUT_MS);

test('the page runs the sample on WebGPU and its disparity equals the native engine\'s', { timeout: TIMEOUT_MS }, async () => {
  const reference = process.env.DRNET_WEB_REFERENCE;
  assert.ok(reference && fs.existsSync(reference), 'DRNET_WEB_REFERENCE must name the native engine\'s _disp.pfm of the sample');
  const { page, logs } = await load('');
  const state = await page.evaluate(() => ({ state: document.body.dataset.state, error: window.drnet.error, info: window.drnet.info }));
  assert.equal(state.state, 'done', `the page stopped: ${state.error}\n${logs.join('\n')}`);
  const r = await page.evaluate(() => {
    const r = window.drnet.result;
    return { width: r.width, height: r.height, disparity: Array.from(r.disparity), occlusion: Array.from(r.occlusion),
      networkSeconds: r.networkSeconds };
  });
  const want = readPfm(reference);
  assert.equal(r.width, want.width);
  assert.equal(r.height, want.height);
  let num = 0, den = 0, finite = 0;
  for (let i = 0; i < want.data.length; i++) {
    const g = r.disparity[i], w = want.data[i];
    if (Number.isFinite(g)) finite++;
    num += (g - w) ** 2;
    den += w ** 2;
  }
  assert.equal(finite, want.data.length, 'every disparity the page returns is finite');
  assert.ok(r.occlusion.every((p) => p >= 0 && p <= 1), 'occlusion probabilities lie in [0, 1]');
  const rel = Math.sqrt(num / den);
  console.log(`adapter: ${state.info.browserAdapter} (${state.info.backend}, ${state.info.deviceType}), subgroups ${state.info.subgroups}; self-check: ${state.info.selfCheck}`);
  console.log(`page: ${r.width}x${r.height} in ${r.networkSeconds.toFixed(2)} s; relative L2 against the native engine ${rel.toExponential(2)} (bound ${BOUND})`);
  assert.ok(rel <= BOUND, `relative L2 ${rel} over ${BOUND}`);
  // the drawn maps are not blank: the disparity canvas holds more than one colour
  const colours = await page.evaluate(() => {
    const c = document.getElementById('disparity');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4 * 97) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return seen.size;
  });
  assert.ok(colours > 20, `the disparity canvas shows ${colours} colours`);
  fs.mkdirSync(path.dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot, fullPage: true });
  assert.ok(fs.statSync(screenshot).size > 10000, 'a screenshot was written');
  console.log(`screenshot: ${screenshot}`);
  await page.close();
});

test('a device below the engine\'s needs is refused on the page with the engine\'s message', { timeout: TIMEOUT_MS }, async () => {
  const { page } = await load('?maxTextureDimension3D=128');
  const s = await page.evaluate(() => ({ state: document.body.dataset.state, error: window.drnet.error,
    shown: document.getElementById('error').textContent }));
  assert.equal(s.state, 'error');
  assert.match(s.error, /max_texture_dimension_3d is 128, the engine needs at least 256/);
  assert.equal(s.shown, s.error, 'the message is on the page');
  await page.close();
});

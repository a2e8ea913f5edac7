// The browser's row of docs/drivers.md's table (scripts/stacks.sh): loads the built page with
// ?runs=2 in headless Chromium and prints what it found as one JSON line: the adapter, its
// subgroup sizes and limits, the self-check, and the network's time on the sample, twice.
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, open, serve } from './browser.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const dist = path.resolve(process.env.DRNET_WEB_DIST || path.join(here, '..', 'dist'));
const server = await serve(dist);
const browser = await launch();
try {
  const base = `http://127.0.0.1:${server.address().port}/`;
  const { page, logs } = await open(browser, base, '?runs=2',
    () => document.body.dataset.state === 'error' || (window.drnet.times || []).length === 2, 30 * 60 * 1000);
  const out = await page.evaluate(() => ({ error: window.drnet.error, info: window.drnet.info, times: window.drnet.times,
    userAgent: navigator.userAgent }));
  if (out.error) {
    console.error(logs.join('\n'));
  }
  console.log(JSON.stringify(out));
} finally {
  await browser.close();
  server.close();
}

// What the dashboard's browser tests share: a headless Chromium (Debian's /usr/bin/chromium) driven by
// playwright-core that records script errors and any request leaving the service, and helpers that read what
// the page drew.

import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const here = dirname(fileURLToPath(import.meta.url));
export const root = join(here, '..', '..');
export const base = (process.env.GEARUQ_E2E_URL || 'http://127.0.0.1:8080').replace(/\/$/, '');
export const artifacts = process.env.GEARUQ_E2E_ARTIFACTS || join(root, 'test-artifacts');
export const JOB_TIMEOUT = Number(process.env.GEARUQ_E2E_JOB_TIMEOUT_MS || 180_000);

const CHROMIUM_ARGS = [
  '--headless',
  '--no-sandbox',
  '--disable-gpu',
  '--disable-background-networking',
  '--disable-component-update',
  '--no-first-run',
  '--disable-sync',
  '--disable-quic',
];

/** A browser with one page; `pageErrors` and `failedRequests` collect what went wrong. */
export async function openBrowser() {
  mkdirSync(artifacts, { recursive: true });
  const userDataDir = mkdtempSync(join(tmpdir(), 'gearuq-e2e-chromium-'));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: CHROMIUM_ARGS,
    viewport: { width: 1440, height: 1000 },
    deviceScaleFactor: 1,
    acceptDownloads: true,
  });
  const page = context.pages()[0] ?? (await context.newPage());
  const pageErrors = [];
  const failedRequests = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => {
    // The browser logs every non-2xx answer; the 422 of a bad spec is expected.
    if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) pageErrors.push(`console: ${m.text()}`);
  });
  page.on('requestfailed', (r) => {
    // An EventSource closed by the page on purpose is not a failure.
    if (!r.url().endsWith('/events')) failedRequests.push(`${r.url()} ${r.failure()?.errorText}`);
  });
  // No network beyond the service: any other origin is a bug (an asset from a CDN).
  await context.route(/^(?!http:\/\/127\.0\.0\.1|http:\/\/localhost)/, (route) => {
    failedRequests.push(`outside request: ${route.request().url()}`);
    return route.abort();
  });
  const close = async () => {
    await context.close();
    rmSync(userDataDir, { recursive: true, force: true });
  };
  return { context, page, pageErrors, failedRequests, close };
}

/** Number of coloured (not grey, not blank) pixels on the canvas under `selector`: drawn series, not axes or grid. */
export async function colouredPixels(page, selector) {
  return page.evaluate((sel) => {
    const canvas = document.querySelector(`${sel} canvas`);
    if (!canvas) return -1;
    const ctx = canvas.getContext('2d');
    const { data } = ctx.getImageData(0, 0, canvas.width, canvas.height);
    let n = 0;
    for (let i = 0; i < data.length; i += 4) {
      const [r, g, b, a] = [data[i], data[i + 1], data[i + 2], data[i + 3]];
      if (a > 0 && Math.max(r, g, b) - Math.min(r, g, b) > 40) n++;
    }
    return n;
  }, selector);
}

/** What the result view holds (`window.__gearuq.inspect()`). */
export const inspect = (page) => page.evaluate(() => window.__gearuq.inspect());

/** uPlot draws on the next animation frame. */
export const nextFrame = (page) => page.waitForFunction(() => true, null, { polling: 'raf' });

// The dashboard against `gearuq serve --auth token` (tests/e2e/run.sh starts it and passes its URL and two
// tokens): a clear message on 401 and 403, the token field kept in sessionStorage, and live progress through
// the event stream read with the token in a header (never in a URL).

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { chromium } from 'playwright-core';

const base = (process.env.GEARUQ_E2E_AUTH_URL || '').replace(/\/$/, '');
const submitter = process.env.GEARUQ_E2E_SUBMITTER_TOKEN || '';
const reader = process.env.GEARUQ_E2E_READER_TOKEN || '';

let context;
let page;
let userDataDir;
const requests = [];

before(async () => {
  if (!base) return;
  userDataDir = mkdtempSync(join(tmpdir(), 'gearuq-e2e-auth-'));
  context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-quic'],
    viewport: { width: 1440, height: 1000 },
  });
  page = context.pages()[0] ?? (await context.newPage());
  page.on('request', (r) => requests.push({ url: r.url(), authorization: r.headers()['authorization'] }));
});

after(async () => {
  await context?.close();
  if (userDataDir) rmSync(userDataDir, { recursive: true, force: true });
});

const setToken = async (token) => {
  await page.fill('[data-testid=token]', token);
  await page.press('[data-testid=token]', 'Enter');
};

test('without a token the page says a token is needed (401)', { skip: !base && 'GEARUQ_E2E_AUTH_URL not set' }, async () => {
  await page.goto(`${base}/`, { waitUntil: 'load' });
  const message = page.locator('[data-testid=auth-message]');
  await message.waitFor({ state: 'visible', timeout: 15_000 });
  assert.match(await message.innerText(), /needs an API token \(401/);
});

test('a reader token lists jobs but its submission is refused with a clear 403 message', { skip: !base && 'no auth server' }, async () => {
  await setToken(reader);
  await page.waitForFunction(() => document.querySelector('[data-testid=auth-message]').hidden, null, { timeout: 15_000 });
  assert.equal(await page.evaluate(() => sessionStorage.getItem('gearuq.token')), reader);
  await page.fill('[data-testid=spec-editor]', JSON.stringify({ solvers: [{ method: 'pc', order: 2 }], uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1, std: 0.05 } }] }));
  await page.click('[data-testid=submit]');
  const message = page.locator('[data-testid=auth-message]');
  await message.waitFor({ state: 'visible', timeout: 15_000 });
  assert.match(await message.innerText(), /role may not do this \(403/);
});

test('with a submitter token a job runs with live progress over the event stream', { skip: !base && 'no auth server' }, async () => {
  await setToken(submitter);
  await page.reload({ waitUntil: 'load' });
  // The token outlives a reload of the tab (sessionStorage).
  assert.equal(await page.inputValue('[data-testid=token]'), submitter);
  const slow = {
    name: 'slow Monte Carlo with a token',
    uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.05 } }],
    solvers: [{ method: 'mc', samples: 400000, seed: 1 }],
    outputs: ['x1'],
  };
  await page.fill('[data-testid=spec-editor]', JSON.stringify(slow, null, 2));
  await page.click('[data-testid=submit]');
  await page.waitForSelector('[data-testid=job-head][data-status=running]', { timeout: 60_000 });
  await page.waitForFunction(
    () => {
      const bar = document.querySelector('[data-testid=job-head] [role=progressbar]');
      const v = bar ? Number(bar.getAttribute('aria-valuenow')) : 0;
      return v > 0 && v < 100;
    },
    null,
    { timeout: 60_000 },
  );
  const streams = requests.filter((r) => r.url.endsWith('/events'));
  assert.ok(streams.length > 0, 'the page follows the running job through /events');
  assert.ok(streams.every((r) => r.authorization === `Bearer ${submitter}`), 'the stream carries the token in its header');
  await page.click('[data-testid=cancel]');
  await page.waitForSelector('[data-testid=job-head][data-status=cancelled]', { timeout: 60_000 });
  assert.equal(await page.locator('[data-testid=auth-message]').isVisible(), false);
  for (const r of requests) {
    assert.ok(!r.url.includes(submitter) && !r.url.includes(reader), `a token in a URL: ${r.url}`);
  }
});

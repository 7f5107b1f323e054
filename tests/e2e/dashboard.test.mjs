// End-to-end test of the dashboard in a real headless Chromium (Debian's /usr/bin/chromium) driven by
// playwright-core. tests/e2e/run.sh starts `gearuq serve` and passes its URL in GEARUQ_E2E_URL.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { artifacts, base, colouredPixels as pixelsUnder, inspect as inspectPage, JOB_TIMEOUT, openBrowser, root } from './browser.mjs';

const quick = readFileSync(join(root, 'examples', 'quick.json'), 'utf8');

let browser;
let page;

before(async () => {
  browser = await openBrowser();
  page = browser.page;
});

after(async () => {
  await browser?.close();
});

const colouredPixels = (testid) => pixelsUnder(page, `[data-testid=${testid}]`);
const inspect = () => inspectPage(page);

test('the page loads with its embedded assets', async () => {
  const res = await page.goto(`${base}/`, { waitUntil: 'load' });
  assert.equal(res.status(), 200);
  assert.match(res.headers()['content-type'], /text\/html/);
  await page.waitForSelector('[data-testid=template] option[value="example:quick"]', { state: 'attached' });
  const js = await page.request.get(`${base}/assets/app.js`);
  assert.equal(js.status(), 200);
  assert.match(js.headers()['content-type'], /javascript/);
  const css = await page.request.get(`${base}/assets/app.css`);
  assert.match(css.headers()['content-type'], /text\/css/);
  await page.waitForSelector('#health.up', { timeout: 15_000 }); // the page reached the service
});

test('quick.json submitted through the form runs to success, followed live', async () => {
  // Pick the example in the form: the editor then holds examples/quick.json as written.
  await page.selectOption('[data-testid=template]', 'example:two-parameters');
  await page.selectOption('[data-testid=template]', 'example:quick');
  await page.waitForFunction((text) => document.querySelector('[data-testid=spec-editor]').value === text, quick);
  await page.click('[data-testid=submit]');
  // The job shows up in the list and in the head of the result view, with a progress bar while it runs.
  await page.waitForSelector('[data-testid=jobs] li.job.selected', { timeout: 15_000 });
  await page.waitForSelector('[data-testid=job-head][data-status=succeeded]', { timeout: JOB_TIMEOUT });
  const item = page.locator('[data-testid=jobs] li.job.selected');
  await item.locator('.badge.succeeded').waitFor({ timeout: 15_000 });
  assert.match(await item.innerText(), /quick look/);
  assert.equal(await item.locator('[role=progressbar]').getAttribute('aria-valuenow'), '100');
  assert.equal(await page.locator('[data-testid=spec-errors]').isVisible(), false);
});

test('the plots hold drawn data for every solver', async () => {
  await page.waitForFunction(() => {
    const v = window.__gearuq.inspect();
    return v && v.mean && v.mean.points > 0 && v.std && v.std.points > 0;
  });
  const v = await inspect();
  assert.equal(v.coord, 'x1');
  // 3 solvers: mean, mean + std, mean - std each on the first plot.
  assert.equal(v.mean.series, 9);
  assert.ok(v.mean.points >= 100, `mean plot has ${v.mean.points} points`);
  assert.ok(v.std.points >= 100);
  // uPlot draws on the next animation frame.
  await page.waitForFunction(() => true, null, { polling: 'raf' });
  const meanPx = await colouredPixels('plot-mean');
  const stdPx = await colouredPixels('plot-std');
  assert.ok(meanPx > 2000, `mean plot canvas has ${meanPx} coloured pixels`);
  assert.ok(stdPx > 1000, `std plot canvas has ${stdPx} coloured pixels`);
  // Axes carry units and the coordinate's name.
  const axes = [...v.mean.axes, ...v.std.axes];
  assert.ok(axes.includes('t (s)'), `axis labels: ${axes}`);
  assert.ok(axes.some((a) => /^x1 \((|m|µ|n|p)m\)$/.test(a)), `axis labels: ${axes}`);
});

test('the error table compares every solver with the reference', async () => {
  const table = page.locator('[data-testid=error-table] table');
  await table.waitFor();
  await page.waitForFunction(() => /all [\d,]+ time points/.test(document.querySelector('[data-testid=error-table]').textContent));
  const rows = table.locator('tbody tr');
  assert.equal(await rows.count(), 3);
  assert.equal(await table.locator('tr.ref').count(), 1);
  const text = await table.innerText();
  for (const label of ['pc-4', 'collocation-16', 'mc-2000']) assert.match(text, new RegExp(label));
  assert.match(text, /\d+(\.\d+)? %/, 'relative errors in percent');
  // Switching the reference recomputes the table.
  await page.selectOption('[data-testid=reference]', 'mc-2000');
  await page.locator('[data-testid=error-table] tr.ref[data-label="mc-2000"]').waitFor();
  assert.match(await page.locator('[data-testid=error-table]').innerText(), /sampling noise/);
});

test('dragging across a plot zooms both plots into the full series', async () => {
  const over = page.locator('[data-testid=plot-mean] .u-over');
  const box = await over.boundingBox();
  const y = box.y + box.height / 2;
  await page.mouse.move(box.x + box.width * 0.3, y);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.38, y, { steps: 8 });
  await page.mouse.up();
  await page.waitForFunction(() => {
    const v = window.__gearuq.inspect();
    return v.window && /full resolution/.test(document.querySelector('[data-testid=zoom-note]').textContent);
  });
  const v = await inspect();
  assert.ok(v.window[0] > 0 && v.window[1] > v.window[0]);
  assert.ok(v.mean.points > 10 && v.mean.points === v.std.points, `zoomed: ${JSON.stringify(v)}`);
  await page.waitForFunction(() => true, null, { polling: 'raf' });
  assert.ok((await colouredPixels('plot-mean')) > 2000);
  await page.screenshot({ path: join(artifacts, 'dashboard-zoom.png'), fullPage: true });
  await page.dblclick('[data-testid=plot-mean] .u-over');
  await page.waitForFunction(() => window.__gearuq.inspect().window === null);
});

test('another coordinate can be chosen', async () => {
  await page.click('[data-coord=y1]');
  await page.waitForFunction(() => {
    const v = window.__gearuq.inspect();
    return v.coord === 'y1' && v.mean.points > 0;
  });
  const axes = (await inspect()).mean.axes;
  assert.ok(axes.some((a) => a.startsWith('y1 (')), `axis labels: ${axes}`);
  await page.click('[data-coord=x1]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'x1');
});

test('the download buttons give the result as JSON and CSV', async () => {
  const json = await page.locator('[data-testid=download-json]').getAttribute('href');
  const csv = await page.locator('[data-testid=download-csv]').getAttribute('href');
  const rj = await page.request.get(`${base}${json}`);
  assert.equal(rj.status(), 200);
  const doc = await rj.json();
  assert.equal(doc.solvers.length, 3);
  const rc = await page.request.get(`${base}${csv}`);
  assert.equal(rc.status(), 200);
  assert.match(await rc.text(), /,/);
});

test('a long job shows live progress and can be cancelled from the page', async () => {
  const events = [];
  const onRequest = (r) => r.url().endsWith('/events') && events.push(r.url());
  page.on('request', onRequest);
  const slow = {
    name: 'slow Monte Carlo, cancelled by the test',
    uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.05 } }],
    solvers: [{ method: 'mc', samples: 400000, seed: 1 }],
    outputs: ['x1'],
  };
  await page.fill('[data-testid=spec-editor]', JSON.stringify(slow, null, 2));
  await page.click('[data-testid=submit]');
  await page.waitForSelector('[data-testid=job-head][data-status=running]', { timeout: 60_000 });
  // The bar in the head moves while the job runs (server-sent events, or the list poll).
  await page.waitForFunction(
    () => {
      const bar = document.querySelector('[data-testid=job-head] [role=progressbar]');
      const v = bar ? Number(bar.getAttribute('aria-valuenow')) : 0;
      return v > 0 && v < 100;
    },
    null,
    // The first progress comes after the first sample block: about 40 s on a 2-core machine under a load of 16.
    { timeout: JOB_TIMEOUT },
  );
  assert.ok(events.length > 0, 'the page follows the running job through /events');
  await page.click('[data-testid=cancel]');
  await page.waitForSelector('[data-testid=job-head][data-status=cancelled]', { timeout: 60_000 });
  await page.locator('[data-testid=jobs] li.job.selected .badge.cancelled').waitFor();
  page.off('request', onRequest);
  // Back to the succeeded quick job for the rest of the checks.
  await page.locator('[data-testid=jobs] li.job', { hasText: 'quick look' }).first().click();
  await page.waitForSelector('[data-testid=job-head][data-status=succeeded]');
  await page.waitForFunction(() => window.__gearuq.inspect()?.mean?.points > 0);
});

test('the preset template spells out every preset value from the service', async () => {
  await page.selectOption('[data-testid=template]', 'preset');
  await page.waitForFunction(() => /"motor_torque"/.test(document.querySelector('[data-testid=spec-editor]').value));
  const spec = JSON.parse(await page.inputValue('[data-testid=spec-editor]'));
  assert.equal(spec.preset, 'guerine2015');
  assert.ok(Object.keys(spec.model).length >= 10, `model: ${Object.keys(spec.model)}`);
  assert.ok(spec.time.mesh_periods > 0);
});

test('a bad spec shows the service\'s errors next to the editor', async () => {
  const bad = {
    name: 'bad spec',
    uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: -0.05 } }],
    solvers: [{ method: 'pc', order: 4 }],
    outputs: ['x1', 'z9'],
    bogus: true,
  };
  await page.fill('[data-testid=spec-editor]', JSON.stringify(bad, null, 2));
  await page.click('[data-testid=submit]');
  const box = page.locator('[data-testid=spec-errors]');
  await box.waitFor({ state: 'visible', timeout: 15_000 });
  const text = await box.innerText();
  assert.match(text, /refused/);
  assert.match(text, /uncertain\[0\]\.distribution\.std/);
  assert.match(text, /bogus/);
  const paths = await box.locator('li code.path').allInnerTexts();
  assert.ok(paths.length >= 2, `paths: ${paths}`);
  // The list sits right under the editor.
  const ed = await page.locator('#editor-wrap').boundingBox();
  const eb = await box.boundingBox();
  assert.ok(eb.y >= ed.y + ed.height - 1 && eb.y - (ed.y + ed.height) < 40, 'errors are next to the editor');
  assert.ok(Math.abs(eb.x - ed.x) < 5);
  // A click on an error selects the offending field in the editor.
  await box.locator('li', { hasText: 'distribution.std' }).click();
  const selected = await page.evaluate(() => {
    const t = document.querySelector('[data-testid=spec-editor]');
    return t.value.slice(t.selectionStart, t.selectionEnd);
  });
  assert.match(selected, /"std"\s*:\s*-0\.05/);
  await page.locator('[data-testid=job-head][data-status=succeeded]').waitFor();
  await page.screenshot({ path: join(artifacts, 'dashboard.png'), fullPage: true });
});

test('a sweep job draws its curve against the speed with bands and resonance marks', async () => {
  const sweep = {
    name: 'small speed sweep',
    time: { mesh_periods: 10, steps_per_period: 40 },
    uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.02 } }],
    solvers: [{ method: 'collocation', nodes: 4 }, { method: 'mc', samples: 100, seed: 3 }],
    sweep: { parameter: 'motor_speed_rpm', from: 300, to: 6000, points: 8, spacing: 'log' },
  };
  await page.fill('[data-testid=spec-editor]', JSON.stringify(sweep, null, 2));
  await page.click('[data-testid=submit]');
  await page.waitForSelector('[data-testid=job-head][data-status=succeeded]', { timeout: JOB_TIMEOUT });
  await page.waitForFunction(() => window.__gearuq.inspect()?.sweep && window.__gearuq.inspect().points > 0);
  const v = await inspect();
  assert.equal(v.quantity, 'rms(dte)');
  assert.equal(v.points, 8);
  // Per solver: two quantile edges, two std edges and the mean.
  assert.equal(v.series, 10);
  // 300 to 6,000 rpm spans 20x: a log speed axis by default; the mesh mode's harmonics fall inside.
  assert.equal(v.logX, true);
  assert.ok(v.resonances >= 3, `${v.resonances} resonances`);
  await page.waitForFunction(() => true, null, { polling: 'raf' });
  const px = await colouredPixels('plot-sweep');
  assert.ok(px > 1000, `sweep plot canvas has ${px} coloured pixels`);
  // Another quantity, and a hover readout naming the speed.
  await page.click('[data-quantity="dynamic_factor"]');
  await page.waitForFunction(() => window.__gearuq.inspect().quantity === 'dynamic_factor');
  const box = await page.locator('[data-testid=plot-sweep] .u-over').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.waitForFunction(() => /motor_speed_rpm = /.test(document.querySelector('[data-testid=sweep-readout]').textContent));
});

test('no script errors and no request left the service', () => {
  assert.deepEqual(browser.pageErrors, []);
  assert.deepEqual(browser.failedRequests, []);
});

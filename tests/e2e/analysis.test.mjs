// End-to-end test of the dashboard's analysis views (tests/e2e/run.sh starts `gearuq serve`): a job with
// quantities of interest and Sobol indices, whose table, histogram (and its x range) and bars must show the
// result's own numbers; the gear quantities dte and mesh_force with the contact-loss marks; a backlash job
// whose mesh-force plot is shaded from its `separated` series (and one without it, which says how to get it);
// a stability-only job's multiplier map; and the adaptive solver's partition next to a stability solver.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { artifacts, base, colouredPixels, inspect, JOB_TIMEOUT, nextFrame, openBrowser } from './browser.mjs';

const UNCERTAIN = [
  { parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.05 } },
  { parameter: 'mesh_stiffness_mean', distribution: { kind: 'uniform', low: 1.6e8, high: 2.4e8 } },
];
const TIME = { mesh_periods: 10, steps_per_period: 40 };

/** Small and fast: 401 time points, three solvers, three quantities (one with thresholds), Sobol indices. */
const QOI_SPEC = {
  name: 'e2e: quantities and Sobol indices',
  time: TIME,
  uncertain: UNCERTAIN,
  sensitivity: true,
  solvers: [
    { method: 'pc', order: 3 },
    { method: 'collocation', nodes: 5 },
    { method: 'mc', samples: 400, seed: 3 },
  ],
  outputs: ['x1', 'dte', 'mesh_force'],
  quantities: [
    { output: 'dte', statistic: 'rms', thresholds: [1.0e-5, 1.5e-5] },
    { output: 'dynamic_factor', thresholds: [2.5] },
    { output: 'contact_loss', thresholds: [0] },
  ],
};

/** The backlash mesh at the paper's 4 % radius case, whose teeth part: with `separated`, and without. */
const BACKLASH_SPEC = {
  name: 'e2e: backlash mesh with separated',
  model: { mesh_contact: 'backlash', backlash: 1e-4 },
  time: TIME,
  uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.04 } }],
  solvers: [
    { method: 'mc', samples: 300, seed: 4 },
    { method: 'collocation', nodes: 6 },
  ],
  outputs: ['dte', 'mesh_force', 'separated'],
};
const BACKLASH_PLAIN_SPEC = { ...BACKLASH_SPEC, name: 'e2e: backlash mesh without separated', outputs: ['dte', 'mesh_force'] };

const STABILITY_SPEC = {
  name: 'e2e: stability only',
  model: { rayleigh_alpha: 0, rayleigh_beta: 0 },
  uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.1 } }],
  solvers: [{ method: 'stability', points: 81 }],
};

const MIXED_SPEC = {
  name: 'e2e: stability listed first, then adaptive',
  time: TIME,
  uncertain: [{ parameter: 'wheel_radius', distribution: { kind: 'normal', mean: 1.0, std: 0.1 } }],
  solvers: [
    { method: 'stability', points: 41 },
    { method: 'adaptive', tolerance: 1e-2 },
  ],
  outputs: ['x1'],
};

let browser;
let page;

before(async () => {
  browser = await openBrowser();
  page = browser.page;
  await page.goto(`${base}/`, { waitUntil: 'load' });
  await page.waitForSelector('#health.up', { timeout: 15_000 });
});

after(async () => {
  await browser?.close();
});

/** Submits `spec` through the editor, waits for success; the job's id and its result without series. */
async function run(spec) {
  await page.fill('[data-testid=spec-editor]', JSON.stringify(spec, null, 2));
  await page.click('[data-testid=submit]');
  await page.waitForFunction((name) => document.querySelector('[data-testid=job-head] h2')?.textContent === name, spec.name, { timeout: 15_000 });
  await page.waitForSelector('[data-testid=job-head][data-status=succeeded]', { timeout: JOB_TIMEOUT });
  const id = await page.evaluate(() => window.__gearuq.state.selected);
  const res = await page.request.get(`${base}/v1/jobs/${id}/result?max_points=2`);
  assert.equal(res.status(), 200);
  return { id, doc: await res.json() };
}

/** The `data-value` of every element matching `selector`, by its `data-solver`. */
const valuesBySolver = (selector) =>
  page.$$eval(selector, (els) => Object.fromEntries(els.map((e) => [e.dataset.solver, e.dataset.value])));

/** Maximal runs of consecutive indices where `below(i)`, as the page counts them. */
function runCount(n, below) {
  let count = 0;
  for (let i = 0; i < n; i++) if (below(i) && (i === 0 || !below(i - 1))) count++;
  return count;
}

let qoi;

test('the QoI table shows every number of the result, solvers side by side', async () => {
  qoi = await run(QOI_SPEC);
  const solvers = qoi.doc.solvers;
  assert.deepEqual(solvers.map((s) => s.label), ['pc-3', 'collocation-5', 'mc-400']);
  await page.waitForSelector('[data-testid=qoi-tables] table');
  const labels = await page.$$eval('[data-testid=qoi-tables] [data-quantity]', (els) => els.map((e) => e.dataset.quantity));
  assert.deepEqual(labels, ['rms(dte)', 'dynamic_factor', 'contact_loss']);
  let checked = 0;
  for (const label of labels) {
    const table = `[data-testid=qoi-tables] [data-quantity="${label}"]`;
    const factor = Number(await page.getAttribute(table, 'data-factor'));
    for (const s of solvers) {
      const q = s.quantities[label];
      const cell = (stat) => `${table} tr[data-stat="${stat}"] td[data-solver="${s.label}"]`;
      const expect = [['mean', q.mean], ['std', q.std], ...Object.entries(q.quantiles).map(([p, v]) => [`q:${p}`, v])];
      for (const e of q.exceedance) expect.push([`p:${e.threshold}`, e.probability]);
      for (const [stat, v] of expect) {
        assert.equal(Number(await page.getAttribute(cell(stat), 'data-value')), v, `${label} ${stat} of ${s.label}`);
        checked++;
      }
      // The text shown is the value in the table's unit, to 4 significant digits.
      const shown = Number(await page.locator(`${cell('mean')} .v`).innerText());
      assert.ok(Math.abs(shown - q.mean * factor) <= 5e-4 * Math.abs(q.mean * factor) + 1e-12, `${label} mean of ${s.label}: ${shown} vs ${q.mean * factor}`);
      assert.equal(await page.getAttribute(cell('from'), 'data-value'), q.from);
      assert.equal(Number(await page.getAttribute(cell('from'), 'data-draws')), q.draws);
      // Monte Carlo's exceedances carry Wilson intervals, shown under the value.
      const withCi = q.exceedance.filter((e) => e.ci95).length;
      assert.equal(await page.locator(`${table} tr[data-stat^="p:"] td[data-solver="${s.label}"] .ci`).count(), withCi);
    }
  }
  assert.equal(solvers[2].quantities['rms(dte)'].from, 'samples');
  assert.equal(solvers[0].quantities['rms(dte)'].from, 'surrogate');
  assert.ok(checked >= 3 * 3 * 9, `checked ${checked} cells`);
});

test('the histogram overlays the solvers with the thresholds marked', async () => {
  await nextFrame(page);
  const h = (await inspect(page)).histogram;
  assert.equal(h.quantity, 'rms(dte)');
  assert.equal(h.series, 3);
  assert.equal(h.thresholds, 2, 'both thresholds drawn');
  const edges = new Set(qoi.doc.solvers.flatMap((s) => s.quantities['rms(dte)'].histogram.edges));
  assert.equal(h.points, edges.size);
  assert.ok((await colouredPixels(page, '[data-testid=plot-qoi]')) > 1500);
  // The exceedance readout is the result's.
  for (const t of [1.0e-5, 1.5e-5]) {
    const shown = await valuesBySolver(`[data-testid=qoi-exceedance] [data-threshold="${t}"] [data-solver]`);
    for (const s of qoi.doc.solvers) {
      assert.equal(Number(shown[s.label]), s.quantities['rms(dte)'].exceedance.find((e) => e.threshold === t).probability);
    }
  }
  await page.selectOption('[data-testid=qoi-select]', 'dynamic_factor');
  await page.waitForFunction(() => window.__gearuq.inspect().histogram.quantity === 'dynamic_factor');
  assert.equal((await inspect(page)).histogram.thresholds, 1);
  assert.equal((await inspect(page)).histogram.unit, '');
});

/** `a` within `tol` of the span `span` of `b`. */
const near = (a, b, span, what) => assert.ok(Math.abs(a - b) <= 1e-9 * Math.abs(span), `${what}: ${a} vs ${b}`);

/** The share of a density histogram's mass outside [lo, hi], as the test counts it. */
function outsideShare(h, lo, hi) {
  let inside = 0;
  let total = 0;
  h.density.forEach((d, j) => {
    const [a, b] = [h.edges[j], h.edges[j + 1]];
    total += d * (b - a);
    inside += d * Math.max(0, Math.min(b, hi) - Math.max(a, lo));
  });
  return 1 - inside / total;
}

test('the histogram opens on the solvers\' central quantiles, says how much lies outside, and shows all on request', async () => {
  await page.selectOption('[data-testid=qoi-select]', 'rms(dte)');
  await page.waitForFunction(() => window.__gearuq.inspect().histogram.quantity === 'rms(dte)');
  const h = (await inspect(page)).histogram;
  const qs = qoi.doc.solvers.map((s) => s.quantities['rms(dte)']);
  const f = h.factor;
  // Every edge of every solver is on the x grid: the data's extent.
  const edges = qs.flatMap((q) => q.histogram.edges);
  near(h.data.min, Math.min(...edges) * f, 1, 'data min');
  near(h.data.max, Math.max(...edges) * f, 1, 'data max');
  // The smallest 0.01 and the largest 0.99 quantile (and the thresholds, 1e-5 and 1.5e-5), padded by 15 %,
  // inside the data.
  const lo = Math.min(...qs.map((q) => q.quantiles['0.01']), 1.0e-5) * f;
  const hi = Math.max(...qs.map((q) => q.quantiles['0.99']), 1.5e-5) * f;
  const pad = 0.15 * (hi - lo);
  const want = { min: Math.max(h.data.min, lo - pad), max: Math.min(h.data.max, hi + pad) };
  const span = want.max - want.min;
  assert.equal(h.range.full, false);
  assert.deepEqual(h.leftOut, []);
  near(h.range.min, want.min, span, 'range min');
  near(h.range.max, want.max, span, 'range max');
  // Each solver's share of histogram mass outside, in the caption too.
  for (const s of qoi.doc.solvers) {
    const share = outsideShare(s.quantities['rms(dte)'].histogram, want.min / f, want.max / f);
    assert.ok(Math.abs(h.outside[s.label] - share) < 1e-9, `${s.label}: ${h.outside[s.label]} vs ${share}`);
    if (share > 0) assert.match(h.rangeNote, new RegExp(`${s.label} [0-9.e-]+`));
  }
  assert.match(h.rangeNote, /^Opened on .* from the solvers’ 0\.01 and 0\.99 quantiles/);
  // The full range is a click away, and back.
  await page.click('[data-testid=qoi-range-toggle]');
  let full = (await inspect(page)).histogram;
  assert.equal(full.range.full, true);
  near(full.range.min, h.data.min, h.data.max - h.data.min, 'full min');
  near(full.range.max, h.data.max, h.data.max - h.data.min, 'full max');
  await page.click('[data-testid=qoi-range-toggle]');
  full = (await inspect(page)).histogram;
  assert.equal(full.range.full, false);
  near(full.range.min, want.min, span, 'central again');
  // A double-click (uPlot's own reset) shows every draw too, and the toggle follows.
  await page.dblclick('[data-testid=plot-qoi] .u-over');
  await page.waitForFunction(() => window.__gearuq.inspect().histogram.range.full === true);
  assert.match((await inspect(page)).histogram.rangeNote, /^Full range/);
  await page.click('[data-testid=qoi-range-toggle]');
  assert.equal((await inspect(page)).histogram.range.full, false);
  // The rule on what no small job produces: a surrogate whose draws extrapolated from -12 to 12 while the
  // others sit near 2 is left out of the range (it would squash them), and most of its mass is outside.
  const far = await page.evaluate(() => {
    const { centralRange, massOutside } = window.__gearuq.histogramRange;
    const q = (lo, hi) => ({ quantiles: { '0.01': lo, '0.5': (lo + hi) / 2, '0.99': hi }, histogram: { edges: [lo, hi], density: [1 / (hi - lo)] } });
    const qs = [q(1.9, 2.1), q(1.85, 2.12), q(-12, 12)];
    const r = centralRange(qs, [], 1);
    return { r, outside: qs.map((x) => massOutside(x.histogram, r.min, r.max)) };
  });
  assert.deepEqual(far.r.left, [2]);
  near(far.r.min, 1.85 - 0.15 * 0.27, 1, 'far min');
  near(far.r.max, 2.12 + 0.15 * 0.27, 1, 'far max');
  assert.deepEqual(far.outside.slice(0, 2), [0, 0]);
  near(far.outside[2], 1 - (0.27 * 1.3) / 24, 1, 'far outside');
});

test('the Sobol bars show each solver\'s indices with the Monte Carlo intervals', async () => {
  const sensitive = qoi.doc.solvers.filter((s) => s.sensitivity);
  assert.equal(sensitive.length, 3);
  const keys = await page.$$eval('[data-testid=sobol-select] option', (os) => os.map((o) => o.value));
  for (const name of Object.keys(sensitive[0].sensitivity.outputs)) assert.ok(keys.includes(`o:${name}`), `${name} in ${keys}`);
  for (const name of Object.keys(sensitive[0].sensitivity.quantities ?? {})) assert.ok(keys.includes(`q:${name}`));
  await page.selectOption('[data-testid=sobol-select]', 'o:x1');
  const params = sensitive[0].sensitivity.parameters;
  assert.deepEqual(params, ['wheel_radius', 'mesh_stiffness_mean']);
  for (const s of sensitive) {
    const ix = s.sensitivity.outputs.x1;
    for (const [i, p] of params.entries()) {
      for (const kind of ['first_order', 'total']) {
        const bar = page.locator(`[data-testid=sobol] .sobol-bar[data-solver="${s.label}"][data-parameter="${p}"][data-kind=${kind}]`);
        assert.equal(Number(await bar.getAttribute('data-value')), ix[kind][i], `${s.label} ${kind} ${p}`);
        const ci = ix[`${kind}_ci95`]?.[i];
        assert.equal(await bar.getAttribute('data-ci'), ci ? `${ci[0]},${ci[1]}` : null);
      }
    }
  }
  // A bar's length is its index on the track's scale ([0, 1] widened to every index and interval end).
  const all = sensitive.flatMap((s) => {
    const ix = s.sensitivity.outputs.x1;
    return [...ix.first_order, ...ix.total, ...(ix.first_order_ci95 ?? []).flat(), ...(ix.total_ci95 ?? []).flat()];
  });
  const [lo, hi] = [Math.min(0, ...all), Math.max(1, ...all)];
  const mc = sensitive.find((s) => s.method === 'mc');
  const bar = page.locator(`[data-testid=sobol] .sobol-bar[data-solver="${mc.label}"][data-parameter=wheel_radius][data-kind=total]`);
  const track = await bar.locator('xpath=..').boundingBox();
  const box = await bar.boundingBox();
  assert.ok(Math.abs(box.width - (Math.abs(mc.sensitivity.outputs.x1.total[0]) / (hi - lo)) * track.width) < 1.5, `bar ${box.width} of ${track.width}`);
  assert.equal((await inspect(page)).sobol.whiskers, 2 * params.length, 'one whisker per Monte Carlo index');
});

test('dte and mesh_force are in the picker, with units and the contact-loss marks', async () => {
  assert.deepEqual((await inspect(page)).coords, ['x1', 'dte', 'mesh_force']);
  assert.match((await inspect(page)).stdCaption, /Monte Carlo \(mc-400\)/);
  await page.click('[data-coord=dte]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'dte');
  assert.ok((await inspect(page)).mean.axes.some((a) => /^dte \((|m|µ|n|p)m\)$/.test(a)));
  await page.click('[data-coord=mesh_force]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'mesh_force');
  await nextFrame(page);
  const v = await inspect(page);
  assert.ok(v.mean.axes.some((a) => /^mesh_force \((|m|k)?N\)$/.test(a)), `axes ${v.mean.axes}`);
  assert.equal(v.mean.series, 9);
  assert.equal(v.separation.zeroLine, true, 'the zero line is drawn (0 is kept in view)');
  // The shaded intervals are where the result's mean − std, and mean, of each solver go below zero.
  const full = await (await page.request.get(`${base}/v1/jobs/${qoi.id}/result?outputs=mesh_force`)).json();
  let minusStd = 0;
  let mean = 0;
  for (const s of full.solvers) {
    const r = s.series.mesh_force;
    minusStd += runCount(r.mean.length, (i) => r.mean[i] - r.std[i] < 0);
    mean += runCount(r.mean.length, (i) => r.mean[i] < 0);
  }
  assert.equal(v.separation.source, 'mesh_force');
  assert.equal(v.separation.minusStd, minusStd);
  assert.equal(v.separation.mean, mean);
  assert.match(v.separation.note, /mean − std of the mesh force below 0.*Ask for output separated/);
  assert.match(await page.locator('[data-testid=mean-title]').textContent(), /teeth separate below 0/);
  // Contact loss: each warning is in the banner with its probability, and the contact_loss quantity agrees.
  for (const s of qoi.doc.solvers) {
    const w = (s.warnings ?? []).find((x) => x.startsWith('contact loss:'));
    const item = page.locator(`[data-testid=contact-loss] li[data-solver="${s.label}"]`);
    if (!w) {
      assert.equal(await item.count(), 0);
      continue;
    }
    const p = Number(/= ([0-9.eE+-]+)/.exec(w)[1]);
    assert.equal(Number(await item.getAttribute('data-probability')), p);
    assert.ok(p > 1e-3);
  }
  await page.screenshot({ path: join(artifacts, 'dashboard-quantities.png'), fullPage: true });
});

test('a backlash job with separated shades the mesh-force plot where the teeth are apart', async () => {
  const { id } = await run(BACKLASH_SPEC);
  await page.waitForFunction(() => window.__gearuq.inspect()?.mean?.points > 0, null, { timeout: 15_000 });
  assert.deepEqual((await inspect(page)).coords, ['dte', 'mesh_force', 'separated']);
  await page.click('[data-coord=mesh_force]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'mesh_force' && window.__gearuq.inspect().separation?.source === 'separated');
  await nextFrame(page);
  const v = await inspect(page);
  const doc = await (await page.request.get(`${base}/v1/jobs/${id}/result?outputs=mesh_force,separated`)).json();
  let light = 0;
  let strong = 0;
  for (const s of doc.solvers) {
    const p = s.series.separated.mean;
    assert.equal(p.length, doc.t.length);
    assert.ok(p.every((x) => x >= 0 && x <= 1), `${s.label}: a probability`);
    light += runCount(p.length, (i) => p[i] > 1e-3);
    strong += runCount(p.length, (i) => p[i] > 0.5);
    // No back-side contact here, so the backlash mesh's force stays at or above 0: the linear mesh's marks
    // (mean − std below 0) would show nothing.
    assert.ok(Math.min(...s.series.mesh_force.mean) >= 0, `${s.label}: mesh force below 0`);
  }
  assert.ok(light > 0, 'the teeth part at this operating point');
  assert.equal(v.separation.light, light);
  assert.equal(v.separation.strong, strong);
  assert.match(v.separation.note, /P\(apart\) > 0\.001.*P\(apart\) > 0\.5/);
  assert.ok((await colouredPixels(page, '[data-testid=plot-mean]')) > 1500);
  await page.screenshot({ path: join(artifacts, 'dashboard-backlash-separated.png'), fullPage: true });
  // `separated` itself plots as a probability, on a 0..1 axis.
  await page.click('[data-coord=separated]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'separated');
  const p = await inspect(page);
  assert.ok(p.mean.axes.includes('P(teeth apart)'), `axes ${p.mean.axes}`);
  assert.deepEqual(p.mean.y, [0, 1]);
  assert.equal(p.separation, null);
});

test('a backlash job without separated says that asking for it shows where contact was lost', async () => {
  await run(BACKLASH_PLAIN_SPEC);
  await page.waitForFunction(() => window.__gearuq.inspect()?.mean?.points > 0, null, { timeout: 15_000 });
  await page.click('[data-coord=mesh_force]');
  await page.waitForFunction(() => window.__gearuq.inspect().coord === 'mesh_force');
  const v = await inspect(page);
  assert.equal(v.separation.source, 'none');
  assert.equal(v.separation.light + v.separation.strong, 0);
  assert.match(v.separation.note, /Backlash mesh: .*ask for output separated/);
  assert.equal(await page.locator('[data-testid=separation-note]').isVisible(), true);
  // The plot's title and the series' tab say what the backlash mesh force means, not the linear mesh's reading.
  const title = await page.locator('[data-testid=mean-title]').textContent();
  assert.match(title, /0 while the teeth are apart, below 0 on back-side contact/);
  assert.doesNotMatch(title, /teeth separate below 0/);
  assert.match(await page.locator('[data-coord=mesh_force]').getAttribute('title'), /back-side contact/);
});

test('a stability-only job draws its multiplier map, not an error', async () => {
  const { doc } = await run(STABILITY_SPEC);
  const map = doc.solvers[0].stability;
  await page.waitForFunction(() => window.__gearuq.inspect()?.stability?.length > 0, null, { timeout: 15_000 });
  await nextFrame(page);
  const v = await inspect(page);
  assert.doesNotMatch(await page.locator('[data-testid=result]').innerText(), /Could not load/);
  assert.deepEqual(v.coords, []);
  assert.equal(await page.locator('[data-testid=series-section]').count(), 0);
  assert.deepEqual(v.stability, [{ parameter: 'wheel_radius', points: map.values.length, series: 1, shaded: map.unstable_intervals.length, unitLine: true }]);
  assert.ok(map.unstable_intervals.length > 0, 'the undamped gear has unstable intervals');
  assert.equal(Number(await page.getAttribute('[data-testid=probability-unstable]', 'data-value')), map.probability_unstable);
  assert.ok((await colouredPixels(page, '[data-testid=plot-stability]')) > 800);
  await page.screenshot({ path: join(artifacts, 'dashboard-stability.png'), fullPage: true });
});

test('stability next to adaptive: the reference is a solver with series, the partition is drawn', async () => {
  const { doc } = await run(MIXED_SPEC);
  await page.waitForFunction(() => window.__gearuq.inspect()?.mean?.points > 0 && window.__gearuq.inspect().adaptive?.length > 0, null, { timeout: 15_000 });
  await nextFrame(page);
  const v = await inspect(page);
  assert.deepEqual(await page.$$eval('[data-testid=reference] option', (os) => os.map((o) => o.value)), ['adaptive-1e-2']);
  assert.deepEqual(v.solvers, ['adaptive-1e-2']);
  assert.equal(v.mean.series, 3);
  assert.doesNotMatch(v.stdCaption, /Monte Carlo/);
  const elements = doc.solvers[1].elements;
  const boundaries = new Set(elements.flatMap((e) => e.bounds[0]));
  assert.equal(v.adaptive[0].points, boundaries.size);
  assert.equal(v.adaptive[0].boundaries, boundaries.size);
  assert.ok((await colouredPixels(page, '[data-testid=plot-adaptive]')) > 500);
  assert.equal(v.stability.length, 1);
});

test('no script errors and no request left the service', () => {
  assert.deepEqual(browser.pageErrors, []);
  assert.deepEqual(browser.failedRequests, []);
});

// The result view of one succeeded job: mean ± std and std plots on a shared zoomable time axis, the error
// table against a reference solver, and the downloads.

import uPlot from 'uplot';
import { api, csvUrl, Job, JobResult, resultUrl, SolverResult } from './api';
import { download, getToken } from './auth';
import { COORDS, describe, displayUnit, el, fmtNum, fmtPct, fmtSeconds, PALETTE, withAlpha } from './units';

/** Points asked for the overview (the whole time span). */
export const OVERVIEW_POINTS = 1500;
/** A zoomed window is drawn from the full series when it holds at most this many points. */
const FULL_WINDOW_POINTS = 6000;

type Data = (number | null)[][];

interface Built {
  mean: Data;
  std: Data;
  /** Standard error of each solver's mean (Monte Carlo), scaled like the data; null for other methods. */
  meanSe: (number[] | null)[];
  points: number;
}

/** Relative L2 distance ‖a − b‖ / ‖b‖ (null when b is all zero or the lengths differ). */
export function relL2(a: number[], b: number[]): number | null {
  if (a.length !== b.length || a.length === 0) return null;
  let num = 0;
  let den = 0;
  for (let i = 0; i < a.length; i++) {
    const d = a[i] - b[i];
    num += d * d;
    den += b[i] * b[i];
  }
  return den > 0 ? Math.sqrt(num / den) : null;
}

function norm(a: number[]): number {
  let s = 0;
  for (const v of a) s += v * v;
  return Math.sqrt(s);
}

/** The reference a person most likely wants: a large Monte Carlo, else the finest collocation, else any MC. */
export function defaultReference(solvers: SolverResult[]): string {
  const by = (m: string) => solvers.filter((s) => s.method === m);
  const size = (s: SolverResult) => s.samples ?? s.runs ?? 0;
  const mc = by('mc').sort((a, b) => size(b) - size(a));
  const col = by('collocation').sort((a, b) => size(b) - size(a));
  if (mc[0] && size(mc[0]) >= 10000) return mc[0].label;
  if (col[0]) return col[0].label;
  if (mc[0]) return mc[0].label;
  return solvers[solvers.length - 1]?.label ?? '';
}

/** Series index on the mean plot of solver k's mean + std (mean − std follows it), and of its mean. */
const upIdx = (k: number) => 1 + 2 * k;
const meanIdx = (n: number, k: number) => 1 + 2 * n + k;

/** Decimals that tell ticks `incr` apart (uPlot's default stops at 3, too few for a zoomed time axis). */
function decimals(incr: number): number {
  const s = String(Number(incr.toPrecision(6)));
  const e = /e-(\d+)$/.exec(s);
  if (e) return Number(e[1]) + (s.split('e')[0].split('.')[1]?.length ?? 0);
  return s.split('.')[1]?.length ?? 0;
}

function tickValues(_u: uPlot, splits: number[], _axis: number, _space: number, incr: number): string[] {
  const d = Math.min(12, decimals(incr));
  return splits.map((v) => (v === null || v === undefined ? '' : (Math.abs(v) < incr / 1e6 ? 0 : v).toFixed(d)));
}

/** Indices `[lo, hi)` of the sorted `t` inside `[a, b]`. */
function windowIndices(t: number[], a: number, b: number): [number, number] {
  const lower = (x: number) => {
    let lo = 0;
    let hi = t.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (t[mid] < x) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  };
  const lo = Math.max(0, lower(a) - 1);
  const hi = Math.min(t.length, lower(b) + 1);
  return [lo, hi];
}

export class ResultView {
  readonly root: HTMLElement;
  private job: Job;
  private outputs: string[];
  private coord: string;
  private ref = '';
  private overview = new Map<string, JobResult>();
  private full = new Map<string, JobResult>();
  private loadingFull = new Map<string, Promise<void>>();
  private hidden = new Set<string>();
  private window: [number, number] | null = null;
  private meanPlot: uPlot | null = null;
  private stdPlot: uPlot | null = null;
  private factor = 1;
  private unit = 'm';
  private built: Built | null = null;
  private resize: ResizeObserver;
  private solvers: SolverResult[] = [];
  private destroyed = false;
  private srcIsFull = false;
  /** The coordinate the plots show now. */
  private plotted = '';

  // Elements
  private coordBar = el('div', { class: 'segmented', role: 'tablist', 'aria-label': 'coordinate' });
  private refSelect = el('select', { 'data-testid': 'reference' });
  private legend = el('div', { class: 'legend', 'data-testid': 'legend' });
  private zoomNote = el('span', { class: 'zoom-note', 'data-testid': 'zoom-note' });
  private meanTitle = el('h3', { class: 'plot-title' });
  private stdTitle = el('h3', { class: 'plot-title' });
  private meanEl = el('div', { class: 'plot', 'data-testid': 'plot-mean' });
  private stdEl = el('div', { class: 'plot', 'data-testid': 'plot-std' });
  private table = el('div', { class: 'table-wrap', 'data-testid': 'error-table' });
  private status = el('div', { class: 'result-status' });

  constructor(job: Job) {
    this.job = job;
    const spec = job.spec ?? {};
    this.outputs = spec.outputs && spec.outputs.length ? spec.outputs : [...COORDS];
    this.coord = this.outputs[0];
    this.root = el('div', { class: 'result-body' });
    this.resize = new ResizeObserver(() => this.fit());
    this.layout();
    void this.load();
  }

  destroy() {
    this.destroyed = true;
    this.resize.disconnect();
    this.meanPlot?.destroy();
    this.stdPlot?.destroy();
    this.root.remove();
  }

  /** For the end-to-end test: what the plots hold. */
  inspect() {
    const series = (u: uPlot | null) =>
      u ? { points: u.data[0]?.length ?? 0, series: u.data.length - 1, axes: u.axes.map((a) => String(a.label ?? '')) } : null;
    return { coord: this.plotted, reference: this.ref, window: this.window, mean: series(this.meanPlot), std: series(this.stdPlot) };
  }

  private layout() {
    const id = this.job.id;
    const downloads = el(
      'div',
      { class: 'downloads' },
      el('a', { class: 'button secondary', href: resultUrl(id), download: `gearuq-${id}.json`, 'data-testid': 'download-json' }, 'Download JSON'),
      el('a', { class: 'button secondary', href: csvUrl(id), download: `gearuq-${id}.csv`, 'data-testid': 'download-csv' }, 'Download CSV'),
    );
    // With a token, a plain link would be refused (it cannot send the header): fetch it with the token.
    for (const a of downloads.querySelectorAll<HTMLAnchorElement>('a')) {
      a.addEventListener('click', (ev) => {
        if (!getToken()) return;
        ev.preventDefault();
        void download(a.href, a.download);
      });
    }
    this.refSelect.addEventListener('change', () => {
      this.ref = this.refSelect.value;
      this.renderTable();
    });
    const reset = el('button', { type: 'button', class: 'secondary small', title: 'show the whole time span (or double-click a plot)' }, 'Reset zoom');
    reset.addEventListener('click', () => this.setWindow(null));
    const out = el('button', { type: 'button', class: 'secondary small', title: 'zoom out by 2' }, 'Zoom out');
    out.addEventListener('click', () => this.zoomOut());

    const controls = el(
      'div',
      { class: 'controls' },
      el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Coordinate'), this.coordBar), downloads),
      el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Time window'), this.zoomNote, out, reset)),
    );
    const plots = el(
      'div',
      { class: 'plots' },
      this.legend,
      this.meanTitle,
      this.meanEl,
      this.stdTitle,
      this.stdEl,
      el('p', { class: 'hint' }, 'Drag across a plot to zoom into a time window (both plots follow, drawn from the full series); double-click to zoom back out. Click a solver in the legend to hide or show it; hover a plot to read the values.'),
    );
    const tableCard = el(
      'div',
      { class: 'errors-card' },
      el(
        'div',
        { class: 'card-head' },
        el('h3', {}, 'Error against a reference'),
        el('label', { class: 'inline' }, 'reference solver ', this.refSelect),
      ),
      this.table,
    );
    this.root.append(this.status, controls, plots, tableCard);
    this.resize.observe(this.meanEl);
  }

  private async load() {
    this.status.textContent = 'Loading the result…';
    try {
      await this.loadOverview(this.coord);
      if (this.destroyed) return;
      this.status.textContent = '';
      const res = this.overview.get(this.coord)!;
      this.solvers = res.solvers;
      this.ref = defaultReference(res.solvers);
      this.refSelect.replaceChildren(
        ...res.solvers.map((s) => el('option', { value: s.label, selected: s.label === this.ref }, s.label)),
      );
      this.renderCoordBar();
      this.rebuild();
      void this.ensureFull(this.coord);
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load the result: ${(e as Error).message}`));
    }
  }

  private async loadOverview(coord: string) {
    if (this.overview.has(coord)) return;
    let res: JobResult;
    try {
      res = await api.result(this.job.id, [coord], OVERVIEW_POINTS);
    } catch {
      res = await api.result(this.job.id, [coord]);
    }
    this.overview.set(coord, res);
    if (res.t.length <= OVERVIEW_POINTS * 1.05 && !this.full.has(coord) && res.t.length === this.expectedPoints()) {
      this.full.set(coord, res);
    }
  }

  /** Points of the full grid, from the spec's time settings when it spells them out. */
  private expectedPoints(): number {
    const t = this.job.spec?.time;
    return t?.mesh_periods && t?.steps_per_period ? t.mesh_periods * t.steps_per_period + 1 : -1;
  }

  private ensureFull(coord: string): Promise<void> {
    if (this.full.has(coord)) return Promise.resolve();
    let p = this.loadingFull.get(coord);
    if (!p) {
      p = api
        .result(this.job.id, [coord])
        .then((res) => {
          this.full.set(coord, res);
          if (this.destroyed) return;
          if (coord === this.coord) {
            this.renderTable();
            this.redraw();
          }
        })
        .catch(() => {
          /* the overview still serves */
        })
        .finally(() => this.loadingFull.delete(coord));
      this.loadingFull.set(coord, p);
    }
    return p;
  }

  private renderCoordBar() {
    this.coordBar.replaceChildren(
      ...this.outputs.map((c) => {
        const b = el(
          'button',
          { type: 'button', role: 'tab', class: c === this.coord ? 'on' : '', 'aria-selected': c === this.coord ? 'true' : 'false', title: describe(c), 'data-coord': c },
          c,
        );
        b.addEventListener('click', () => void this.selectCoord(c));
        return b;
      }),
    );
  }

  private async selectCoord(c: string) {
    if (c === this.coord) return;
    this.coord = c;
    this.renderCoordBar();
    this.status.textContent = 'Loading…';
    try {
      await this.loadOverview(c);
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load ${c}: ${(e as Error).message}`));
      return;
    }
    if (this.destroyed || c !== this.coord) return;
    this.status.textContent = '';
    this.rebuild();
    void this.ensureFull(c);
  }

  /** Picks the unit from the overview, then recreates both plots. */
  private rebuild() {
    const res = this.overview.get(this.coord)!;
    let maxAbs = 0;
    for (const s of res.solvers) {
      const r = s.series[this.coord];
      if (!r) continue;
      for (let i = 0; i < r.mean.length; i++) maxAbs = Math.max(maxAbs, Math.abs(r.mean[i]) + r.std[i]);
    }
    ({ unit: this.unit, factor: this.factor } = displayUnit(this.coord, maxAbs));
    this.meanTitle.replaceChildren(
      el('span', { class: 'coord' }, this.coord),
      ` mean ± std `,
      el('span', { class: 'sub' }, `— ${describe(this.coord)}, dynamic component, ${this.unit}`),
    );
    this.stdTitle.replaceChildren(
      el('span', { class: 'coord' }, this.coord),
      ` standard deviation `,
      el('span', { class: 'sub' }, `— ${this.unit}; Monte Carlo with its ±2 standard-error band`),
    );
    this.meanPlot?.destroy();
    this.stdPlot?.destroy();
    this.built = this.build();
    this.plotted = this.coord;
    const width = this.width();
    const colour = (k: number) => PALETTE[k % PALETTE.length];
    const sync = { key: `gearuq-${this.job.id}`, setSeries: false };
    const common = (): Partial<uPlot.Options> => ({
      width,
      cursor: {
        sync,
        drag: { x: true, y: false, setScale: false },
        bind: {
          dblclick: () => () => {
            this.setWindow(null);
            return null;
          },
        },
      },
      legend: { show: false },
      scales: { x: { time: false } },
      hooks: {
        setSelect: [(u: uPlot) => this.onSelect(u)],
        setCursor: [(u: uPlot) => this.onCursor(u)],
      },
    });
    const xAxis = (): uPlot.Axis => ({
      label: 't (s)',
      labelSize: 22,
      stroke: '#445',
      grid: { stroke: '#eceff4' },
      ticks: { stroke: '#d5dae3' },
      values: tickValues,
    });
    const yAxis = (label: string): uPlot.Axis => ({
      label,
      labelSize: 22,
      size: 64,
      values: tickValues,
      stroke: '#445',
      grid: { stroke: '#eceff4' },
      ticks: { stroke: '#d5dae3' },
    });

    // Every band first, then every mean on top of them (uPlot draws in series order).
    const meanSeries: uPlot.Series[] = [{ label: 't (s)' }];
    const meanBands: uPlot.Band[] = [];
    res.solvers.forEach((s, k) => {
      const c = colour(k);
      const show = !this.hidden.has(s.label);
      meanSeries.push(
        { label: `${s.label} mean + std`, stroke: withAlpha(c, 0.35), width: 0.6, show, points: { show: false } },
        { label: `${s.label} mean − std`, stroke: withAlpha(c, 0.35), width: 0.6, show, points: { show: false } },
      );
      meanBands.push({ series: [upIdx(k), upIdx(k) + 1], fill: withAlpha(c, 0.1) });
    });
    res.solvers.forEach((s, k) => {
      meanSeries.push({ label: `${s.label} mean`, stroke: colour(k), width: 1.3, show: !this.hidden.has(s.label), points: { show: false } });
    });
    this.meanPlot = new uPlot(
      {
        ...common(),
        height: 320,
        series: meanSeries,
        bands: meanBands,
        axes: [xAxis(), yAxis(`${this.coord} (${this.unit})`)],
      } as uPlot.Options,
      this.built.mean as uPlot.AlignedData,
      this.meanEl,
    );

    const stdSeries: uPlot.Series[] = [{ label: 't (s)' }];
    const stdBands: uPlot.Band[] = [];
    res.solvers.forEach((s, k) => {
      const c = colour(k);
      const show = !this.hidden.has(s.label);
      stdSeries.push({ label: `${s.label} std`, stroke: c, width: 1.4, show, points: { show: false } });
      if (s.series[this.coord]?.std_stderr) {
        const i = stdSeries.length;
        stdSeries.push(
          { label: `${s.label} std + 2 se`, stroke: 'transparent', width: 0, show, points: { show: false } },
          { label: `${s.label} std − 2 se`, stroke: 'transparent', width: 0, show, points: { show: false } },
        );
        stdBands.push({ series: [i, i + 1], fill: withAlpha(c, 0.16) });
      }
    });
    this.stdPlot = new uPlot(
      {
        ...common(),
        height: 220,
        series: stdSeries,
        bands: stdBands,
        scales: { x: { time: false }, y: { range: (_u: uPlot, _min: number, max: number) => [0, max > 0 ? max * 1.08 : 1] } },
        axes: [xAxis(), yAxis(`std ${this.coord} (${this.unit})`)],
      } as uPlot.Options,
      this.built.std as uPlot.AlignedData,
      this.stdEl,
    );
    this.renderLegend();
    this.renderZoomNote();
    this.renderTable();
  }

  /** Plot data for the current coordinate and window. */
  private build(): Built {
    const ov = this.overview.get(this.coord)!;
    let src = ov;
    let lo = 0;
    let hi = ov.t.length;
    const whole = this.full.get(this.coord);
    if (!this.window && whole && whole.t.length <= FULL_WINDOW_POINTS) {
      src = whole;
      hi = whole.t.length;
    }
    if (this.window) {
      const full = this.full.get(this.coord);
      if (full) {
        const [a, b] = windowIndices(full.t, ...this.window);
        if (b - a <= FULL_WINDOW_POINTS) {
          src = full;
          [lo, hi] = [a, b];
        }
      }
      if (src === ov) {
        [lo, hi] = windowIndices(ov.t, ...this.window);
        void this.ensureFull(this.coord);
      }
    }
    const f = this.factor;
    const t = src.t.slice(lo, hi);
    const mean: Data = [t];
    const std: Data = [t];
    const means: (number | null)[][] = [];
    const meanSe: (number[] | null)[] = [];
    for (const s of src.solvers) {
      const r = s.series[this.coord];
      const m = r ? r.mean.slice(lo, hi) : [];
      const sd = r ? r.std.slice(lo, hi) : [];
      mean.push(
        m.map((v, i) => (v + sd[i]) * f),
        m.map((v, i) => (v - sd[i]) * f),
      );
      means.push(m.map((v) => v * f));
      meanSe.push(r?.mean_stderr ? r.mean_stderr.slice(lo, hi).map((v) => v * f) : null);
      std.push(sd.map((v) => v * f));
      if (r?.std_stderr) {
        const se = r.std_stderr.slice(lo, hi);
        std.push(
          sd.map((v, i) => (v + 2 * se[i]) * f),
          sd.map((v, i) => Math.max(0, v - 2 * se[i]) * f),
        );
      }
    }
    mean.push(...means);
    this.srcIsFull = src !== ov || this.full.get(this.coord) === ov;
    return { mean, std, meanSe, points: t.length };
  }

  private redraw() {
    if (!this.meanPlot || !this.stdPlot) return;
    this.built = this.build();
    this.meanPlot.setData(this.built.mean as uPlot.AlignedData);
    this.stdPlot.setData(this.built.std as uPlot.AlignedData);
    this.renderZoomNote();
  }

  private onSelect(u: uPlot) {
    const { left, width } = u.select;
    if (width < 4) return;
    const a = u.posToVal(left, 'x');
    const b = u.posToVal(left + width, 'x');
    u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    this.setWindow([Math.min(a, b), Math.max(a, b)]);
  }

  setWindow(w: [number, number] | null) {
    const same = (p: [number, number] | null, q: [number, number] | null) =>
      p === q || (!!p && !!q && Math.abs(p[0] - q[0]) < 1e-12 && Math.abs(p[1] - q[1]) < 1e-12);
    if (same(w, this.window)) return;
    const t = this.overview.get(this.coord)?.t;
    if (w && t && t.length && w[0] <= t[0] && w[1] >= t[t.length - 1]) w = null;
    this.window = w;
    this.redraw();
  }

  private zoomOut() {
    const t = this.overview.get(this.coord)?.t;
    if (!this.window || !t?.length) return;
    const [a, b] = this.window;
    const half = b - a;
    const t0 = t[0];
    const t1 = t[t.length - 1];
    let lo = a - half / 2;
    let hi = b + half / 2;
    if (lo < t0) [lo, hi] = [t0, Math.min(t1, hi + (t0 - lo))];
    if (hi > t1) [lo, hi] = [Math.max(t0, lo - (hi - t1)), t1];
    this.setWindow([lo, hi]);
  }

  private renderZoomNote() {
    const pts = this.built?.points ?? 0;
    const t = this.built?.mean[0] as number[] | undefined;
    const span = t && t.length ? `${fmtNum(t[0], 4)} – ${fmtNum(t[t.length - 1], 4)} s` : '';
    const what = this.window
      ? this.srcIsFull
        ? `full resolution, ${pts.toLocaleString()} points`
        : `${pts.toLocaleString()} overview points, loading the full series…`
      : this.srcIsFull
        ? `whole run, all ${pts.toLocaleString()} points`
        : `whole run, overview of ${pts.toLocaleString()} points`;
    this.zoomNote.replaceChildren(el('strong', {}, span), ` · ${what}`);
  }

  private renderLegend() {
    this.legend.replaceChildren(
      ...this.solvers.map((s, k) => {
        const c = PALETTE[k % PALETTE.length];
        const off = this.hidden.has(s.label);
        const item = el(
          'button',
          { type: 'button', class: `legend-item${off ? ' off' : ''}`, 'aria-pressed': off ? 'false' : 'true', 'data-label': s.label, title: 'show or hide' },
          el('span', { class: 'swatch', style: `--c:${c}` }),
          el('span', { class: 'legend-label' }, s.label),
          el('span', { class: 'legend-value', 'data-k': k }),
        );
        item.addEventListener('click', () => this.toggle(s.label, k));
        return item;
      }),
    );
    this.onCursor(null);
  }

  private toggle(label: string, k: number) {
    const show = this.hidden.has(label);
    if (show) this.hidden.delete(label);
    else this.hidden.add(label);
    const n = this.solvers.length;
    for (const i of [upIdx(k), upIdx(k) + 1, meanIdx(n, k)]) this.meanPlot?.setSeries(i, { show });
    if (this.stdPlot) {
      this.stdPlot.series.forEach((se, i) => {
        if (i > 0 && typeof se.label === 'string' && se.label.startsWith(`${label} std`)) this.stdPlot!.setSeries(i, { show });
      });
    }
    this.renderLegend();
  }

  private onCursor(u: uPlot | null) {
    const idx = u?.cursor.idx;
    const d = this.built?.mean;
    const values = this.legend.querySelectorAll<HTMLElement>('.legend-value');
    values.forEach((v) => {
      const k = Number(v.dataset.k);
      if (idx === null || idx === undefined || !d) {
        v.textContent = '';
        return;
      }
      const m = d[meanIdx(this.solvers.length, k)]?.[idx];
      const up = d[upIdx(k)]?.[idx];
      if (m === null || m === undefined || up === null || up === undefined) {
        v.textContent = '';
        return;
      }
      const se = this.built?.meanSe[k]?.[idx];
      v.textContent = `${fmtNum(m)} ± ${fmtNum(up - m)} ${this.unit}${se !== undefined ? ` (s.e. ${fmtNum(se, 2)})` : ''}`;
      v.title = 'mean ± std at the cursor' + (se !== undefined ? '; s.e.: standard error of the Monte Carlo mean' : '');
    });
    const t = idx !== null && idx !== undefined && d ? (d[0][idx] as number) : null;
    this.legend.dataset.t = t === null ? '' : `t = ${fmtNum(t, 5)} s`;
  }

  private renderTable() {
    const full = this.full.get(this.coord);
    const res = full ?? this.overview.get(this.coord);
    if (!res) return;
    const ref = res.solvers.find((s) => s.label === this.ref);
    const refSeries = ref?.series[this.coord];
    const head = el(
      'tr',
      {},
      el('th', {}, 'solver'),
      el('th', {}, 'method'),
      el('th', { class: 'num' }, 'runs'),
      el('th', { class: 'num' }, 'elapsed'),
      el('th', { class: 'num', title: '‖mean − mean_ref‖₂ / ‖mean_ref‖₂ over every t' }, `error of mean`),
      el('th', { class: 'num', title: '‖std − std_ref‖₂ / ‖std_ref‖₂ over every t' }, `error of std`),
      el('th', { class: 'num', title: "the solver's own error_estimate (relative L2, the larger of mean and std, over all outputs)" }, 'own estimate'),
    );
    const grade = (v: number | null) => (v === null ? '' : v < 0.01 ? 'good' : v < 0.1 ? 'fair' : 'poor');
    const rows = res.solvers.map((s, k) => {
      const r = s.series[this.coord];
      const isRef = s.label === this.ref;
      const em = !isRef && r && refSeries ? relL2(r.mean, refSeries.mean) : null;
      const es = !isRef && r && refSeries ? relL2(r.std, refSeries.std) : null;
      const runs = s.method === 'mc' ? `${(s.samples ?? s.runs ?? 0).toLocaleString()} samples` : s.runs !== undefined ? s.runs.toLocaleString() : '–';
      return el(
        'tr',
        { class: isRef ? 'ref' : '', 'data-label': s.label },
        el('td', {}, el('span', { class: 'swatch', style: `--c:${PALETTE[k % PALETTE.length]}` }), s.label, isRef ? el('span', { class: 'tag' }, 'reference') : null),
        el('td', {}, s.method),
        el('td', { class: 'num' }, runs),
        el('td', { class: 'num' }, fmtSeconds(s.elapsed_s)),
        el('td', { class: `num ${grade(em)}` }, isRef ? '—' : fmtPct(em)),
        el('td', { class: `num ${grade(es)}` }, isRef ? '—' : fmtPct(es)),
        el('td', { class: 'num' }, s.error_estimate !== undefined && s.error_estimate !== null ? fmtPct(s.error_estimate) : '–'),
      );
    });
    const notes: (HTMLElement | null)[] = [
      el(
        'p',
        { class: 'hint' },
        `Relative L2 error of ${this.coord} against ${this.ref}, over ${full ? `all ${res.t.length.toLocaleString()} time points` : `the ${res.t.length.toLocaleString()}-point overview (full series loading…)`}. Green below 1 %, amber below 10 %, red above.`,
      ),
    ];
    if (refSeries?.mean_stderr && refSeries.std_stderr) {
      const nm = norm(refSeries.mean_stderr) / norm(refSeries.mean);
      const ns = norm(refSeries.std_stderr) / norm(refSeries.std);
      notes.push(
        el(
          'p',
          { class: 'hint warn' },
          `The reference ${this.ref} is a Monte Carlo estimate with its own sampling noise: ‖standard error‖ / ‖value‖ is ${fmtPct(nm)} for the mean and ${fmtPct(ns)} for the std. Differences below that are not resolved.`,
        ),
      );
    }
    this.table.replaceChildren(el('table', { class: 'errors' }, el('thead', {}, head), el('tbody', {}, ...rows)), ...notes.filter((x): x is HTMLElement => x !== null));
  }

  private width(): number {
    return Math.max(320, Math.floor(this.meanEl.clientWidth || this.root.clientWidth || 800));
  }

  private fit() {
    const w = this.width();
    if (this.meanPlot && Math.abs(this.meanPlot.width - w) > 2) {
      this.meanPlot.setSize({ width: w, height: 320 });
      this.stdPlot?.setSize({ width: w, height: 220 });
    }
  }
}

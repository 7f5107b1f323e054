// The mean ± std and std plots of one coordinate on a shared, zoomable time axis, with the legend that hides
// a solver and reads the values at the cursor.

import uPlot from 'uplot';
import { SolverResult } from './api';
import { windowIndices, xAxis, yAxis } from './plot-axes';
import { Rule, ruleY, runs, shadeX, Shade } from './plot-marks';
import { SeriesStore } from './series-store';
import { describe, displayUnit, el, fmtNum, isTotal, withAlpha } from './units';

/**
 * Where teeth separate. From the `separated` series when the job has it: P(apart) above SOME_APART (light),
 * above MOST_APART (strong). Without it, for the linear mesh: the mesh force's mean − std below zero (light),
 * its mean below zero (strong). The backlash mesh's force is 0 while the teeth are apart (and below zero only on
 * back-side contact), so it cannot show where they are apart: without `separated` nothing is shaded.
 */
const SEPARATION_STD = 'rgba(213, 94, 0, 0.10)';
const SEPARATION_MEAN = 'rgba(179, 38, 30, 0.22)';
export const SOME_APART = 1e-3;
export const MOST_APART = 0.5;
const PROBABILITY = 'separated';
const ZERO_LINE: Rule = { at: 0, stroke: '#b3261e', label: 'mesh force 0: teeth separate below', dash: [6, 4] };
const BACKLASH_ZERO_LINE: Rule = { ...ZERO_LINE, label: 'mesh force 0: teeth apart (below: back-side contact)' };

/** A zoomed window is drawn from the full series when it holds at most this many points. */
const FULL_WINDOW_POINTS = 6000;
const MEAN_HEIGHT = 320;
const STD_HEIGHT = 220;

type Data = (number | null)[][];

/** What the job tells the plots about contact loss: its mesh, and whether it reported `separated`. */
export interface ContactContext {
  backlash: boolean;
  hasSeparated: boolean;
}

/** Where the shading of the mesh-force plot comes from. */
type ShadeSource = 'separated' | 'mesh_force' | 'none';

interface Built {
  mean: Data;
  std: Data;
  /** Standard error of each solver's mean (Monte Carlo), scaled like the data; null for other methods. */
  meanSe: (number[] | null)[];
  points: number;
}

/** Series index on the mean plot of solver k's mean + std (mean − std follows it), and of its mean. */
const upIdx = (k: number) => 1 + 2 * k;
const meanIdx = (n: number, k: number) => 1 + 2 * n + k;

export class SeriesPlots {
  readonly legend = el('div', { class: 'legend', 'data-testid': 'legend' });
  readonly zoomNote = el('span', { class: 'zoom-note', 'data-testid': 'zoom-note' });
  readonly meanTitle = el('h3', { class: 'plot-title', 'data-testid': 'mean-title' });
  readonly stdTitle = el('h3', { class: 'plot-title' });
  readonly meanEl = el('div', { class: 'plot', 'data-testid': 'plot-mean' });
  readonly stdEl = el('div', { class: 'plot', 'data-testid': 'plot-std' });
  /** The mesh-force plot's caption for its shading (empty on the other plots). */
  readonly shadeNote = el('p', { class: 'hint shade-note', 'data-testid': 'separation-note' });
  window: [number, number] | null = null;
  private meanPlot: uPlot | null = null;
  private stdPlot: uPlot | null = null;
  private factor = 1;
  private unit = 'm';
  private built: Built | null = null;
  private hidden = new Set<string>();
  private solvers: SolverResult[] = [];
  private srcIsFull = false;
  private coord = '';
  /**
   * The mesh-force plot's shaded time intervals: light and strong (from `separated`: P(apart) above
   * SOME_APART and MOST_APART; else the mean − std and the mean below 0).
   */
  private separation: { light: Shade[]; strong: Shade[]; source: ShadeSource } = { light: [], strong: [], source: 'none' };
  private zeroDrawn = false;
  private contact: ContactContext = { backlash: false, hasSeparated: false };

  constructor(
    private readonly store: SeriesStore,
    private readonly syncKey: string,
    private readonly colour: (label: string) => string,
  ) {}

  destroy() {
    this.meanPlot?.destroy();
    this.stdPlot?.destroy();
  }

  /** The job's mesh and whether it has `separated` (set before the first `show`). */
  setContact(contact: ContactContext) {
    this.contact = contact;
  }

  /** For the end-to-end test: what the plots hold. */
  inspect() {
    const series = (u: uPlot | null) =>
      u
        ? { points: u.data[0]?.length ?? 0, series: u.data.length - 1, axes: u.axes.map((a) => String(a.label ?? '')), y: [u.scales.y?.min ?? null, u.scales.y?.max ?? null] }
        : null;
    const sep = this.separation;
    const separation =
      this.coord === 'mesh_force'
        ? {
            source: sep.source,
            light: sep.light.length,
            strong: sep.strong.length,
            // The linear mesh's marks, by their old names.
            minusStd: sep.source === 'mesh_force' ? sep.light.length : 0,
            mean: sep.source === 'mesh_force' ? sep.strong.length : 0,
            zeroLine: this.zeroDrawn,
            note: this.shadeNote.textContent ?? '',
          }
        : null;
    return {
      coord: this.coord,
      window: this.window,
      solvers: this.solvers.map((s) => s.label),
      stdCaption: this.stdTitle.textContent ?? '',
      mean: series(this.meanPlot),
      std: series(this.stdPlot),
      separation,
    };
  }

  /** Picks the unit from the overview of `coord`, then recreates both plots. */
  show(coord: string, width: number) {
    this.coord = coord;
    const res = this.store.overview.get(coord)!;
    // Solvers without this series (the stability solver has none) are left out.
    this.solvers = res.solvers.filter((s) => s.series[coord]);
    let maxAbs = 0;
    for (const s of this.solvers) {
      const r = s.series[coord];
      for (let i = 0; i < r.mean.length; i++) maxAbs = Math.max(maxAbs, Math.abs(r.mean[i]) + r.std[i]);
    }
    ({ unit: this.unit, factor: this.factor } = displayUnit(coord, maxAbs));
    const probability = coord === PROBABILITY;
    const kind = probability ? 'a probability, 0 to 1' : `${isTotal(coord) ? 'whole value' : 'dynamic component'}, ${this.unit}`;
    this.meanTitle.replaceChildren(
      el('span', { class: 'coord' }, coord),
      ` mean ± std `,
      el('span', { class: 'sub' }, `— ${describe(coord, this.contact.backlash)}, ${kind}`),
    );
    const withSe = this.solvers.filter((s) => s.series[coord].std_stderr).map((s) => s.label);
    this.stdTitle.replaceChildren(
      el('span', { class: 'coord' }, coord),
      ` standard deviation `,
      el('span', { class: 'sub' }, `— ${probability ? 'sqrt(p (1 − p))' : this.unit}${withSe.length ? `; Monte Carlo (${withSe.join(', ')}) with its ±2 standard-error band` : ''}`),
    );
    this.meanPlot?.destroy();
    this.stdPlot?.destroy();
    this.built = this.build();
    const colour = (k: number) => this.colour(this.solvers[k].label);
    const sync = { key: this.syncKey, setSeries: false };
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
    const force = coord === 'mesh_force';

    // Every band first, then every mean on top of them (uPlot draws in series order).
    const meanSeries: uPlot.Series[] = [{ label: 't (s)' }];
    const meanBands: uPlot.Band[] = [];
    this.solvers.forEach((s, k) => {
      const c = colour(k);
      const show = !this.hidden.has(s.label);
      meanSeries.push(
        { label: `${s.label} mean + std`, stroke: withAlpha(c, 0.35), width: 0.6, show, points: { show: false } },
        { label: `${s.label} mean − std`, stroke: withAlpha(c, 0.35), width: 0.6, show, points: { show: false } },
      );
      meanBands.push({ series: [upIdx(k), upIdx(k) + 1], fill: withAlpha(c, 0.1) });
    });
    this.solvers.forEach((s, k) => {
      meanSeries.push({ label: `${s.label} mean`, stroke: colour(k), width: 1.3, show: !this.hidden.has(s.label), points: { show: false } });
    });
    this.meanPlot = new uPlot(
      {
        ...common(),
        height: MEAN_HEIGHT,
        series: meanSeries,
        bands: meanBands,
        axes: [xAxis('t (s)'), yAxis(probability ? 'P(teeth apart)' : `${coord} (${this.unit})`)],
        // A probability keeps its 0..1 axis.
        ...(probability ? { scales: { x: { time: false }, y: { range: [0, 1] as uPlot.Range.MinMax } } } : {}),
        // The mesh force's plot keeps 0 in view, with the intervals where teeth would separate shaded.
        ...(force
          ? {
              scales: { x: { time: false }, y: { range: (_u: uPlot, min: number, max: number) => { const lo = Math.min(0, min); const hi = Math.max(0, max); const pad = (hi - lo) * 0.05 || 1; return [lo - pad, hi + pad]; } } },
              hooks: {
                ...common().hooks,
                drawClear: [(u: uPlot) => shadeX(u, [...this.separation.light, ...this.separation.strong])],
                draw: [(u: uPlot) => (this.zeroDrawn = ruleY(u, this.contact.backlash ? BACKLASH_ZERO_LINE : ZERO_LINE))],
              },
            }
          : {}),
      } as uPlot.Options,
      this.built.mean as uPlot.AlignedData,
      this.meanEl,
    );

    const stdSeries: uPlot.Series[] = [{ label: 't (s)' }];
    const stdBands: uPlot.Band[] = [];
    this.solvers.forEach((s, k) => {
      const c = colour(k);
      const show = !this.hidden.has(s.label);
      stdSeries.push({ label: `${s.label} std`, stroke: c, width: 1.4, show, points: { show: false } });
      if (s.series[coord]?.std_stderr) {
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
        height: STD_HEIGHT,
        series: stdSeries,
        bands: stdBands,
        scales: { x: { time: false }, y: { range: (_u: uPlot, _min: number, max: number) => [0, max > 0 ? max * 1.08 : 1] } },
        axes: [xAxis('t (s)'), yAxis(probability ? `std ${coord}` : `std ${coord} (${this.unit})`)],
      } as uPlot.Options,
      this.built.std as uPlot.AlignedData,
      this.stdEl,
    );
    this.renderLegend();
    this.renderZoomNote();
  }

  /** Plot data for the current coordinate and window. */
  private build(): Built {
    const ov = this.store.overview.get(this.coord)!;
    let src = ov;
    let lo = 0;
    let hi = ov.t.length;
    const whole = this.store.full.get(this.coord);
    if (!this.window && whole && whole.t.length <= FULL_WINDOW_POINTS) {
      src = whole;
      hi = whole.t.length;
    }
    if (this.window) {
      const full = this.store.full.get(this.coord);
      if (full) {
        const [a, b] = windowIndices(full.t, ...this.window);
        if (b - a <= FULL_WINDOW_POINTS) {
          src = full;
          [lo, hi] = [a, b];
        }
      }
      if (src === ov) {
        [lo, hi] = windowIndices(ov.t, ...this.window);
        void this.store.ensureFull(this.coord);
      }
    }
    const f = this.factor;
    const t = src.t.slice(lo, hi);
    const mean: Data = [t];
    const std: Data = [t];
    const means: (number | null)[][] = [];
    const meanSe: (number[] | null)[] = [];
    const shown = new Set(this.solvers.map((s) => s.label));
    const fromForce = this.coord === 'mesh_force' && !this.contact.hasSeparated && !this.contact.backlash;
    const sep = { light: [] as Shade[], strong: [] as Shade[] };
    // A probability's mean ± std stays inside 0..1.
    const clip = this.coord === PROBABILITY ? (v: number) => Math.min(1, Math.max(0, v)) : (v: number) => v;
    for (const s of src.solvers) {
      if (!shown.has(s.label)) continue;
      const r = s.series[this.coord];
      const m = r ? r.mean.slice(lo, hi) : [];
      const sd = r ? r.std.slice(lo, hi) : [];
      mean.push(
        m.map((v, i) => clip(v + sd[i]) * f),
        m.map((v, i) => clip(v - sd[i]) * f),
      );
      means.push(m.map((v) => v * f));
      meanSe.push(r?.mean_stderr ? r.mean_stderr.slice(lo, hi).map((v) => v * f) : null);
      std.push(sd.map((v) => v * f));
      if (fromForce) {
        sep.light.push(...runs(t, (i) => m[i] - sd[i] < 0).map(([from, to]) => ({ from, to, fill: SEPARATION_STD })));
        sep.strong.push(...runs(t, (i) => m[i] < 0).map(([from, to]) => ({ from, to, fill: SEPARATION_MEAN })));
      }
      if (r?.std_stderr) {
        const se = r.std_stderr.slice(lo, hi);
        std.push(
          sd.map((v, i) => (v + 2 * se[i]) * f),
          sd.map((v, i) => Math.max(0, v - 2 * se[i]) * f),
        );
      }
    }
    mean.push(...means);
    this.separation = this.coord !== 'mesh_force' ? { ...sep, source: 'none' } : fromForce ? { ...sep, source: 'mesh_force' } : this.apartShades(shown);
    this.renderShadeNote();
    this.srcIsFull = src !== ov || this.store.full.get(this.coord) === ov;
    return { mean, std, meanSe, points: t.length };
  }

  /**
   * The mesh-force plot's shades from the `separated` series (the full one once it is in, the overview until
   * then: a stride of it can miss short intervals), per shown solver; none without the series.
   */
  private apartShades(shown: Set<string>): { light: Shade[]; strong: Shade[]; source: ShadeSource } {
    const res = this.store.full.get(PROBABILITY) ?? this.store.overview.get(PROBABILITY);
    const out = { light: [] as Shade[], strong: [] as Shade[], source: 'none' as ShadeSource };
    if (!this.contact.hasSeparated || !res) return out;
    out.source = 'separated';
    for (const s of res.solvers) {
      const p = s.series[PROBABILITY]?.mean;
      if (!shown.has(s.label) || !p) continue;
      out.light.push(...runs(res.t, (i) => p[i] > SOME_APART).map(([from, to]) => ({ from, to, fill: SEPARATION_STD })));
      out.strong.push(...runs(res.t, (i) => p[i] > MOST_APART).map(([from, to]) => ({ from, to, fill: SEPARATION_MEAN })));
    }
    return out;
  }

  /** Says what the mesh-force plot's shading shows, or why a backlash job's shows nothing. */
  private renderShadeNote() {
    const swatch = (fill: string) => el('span', { class: 'swatch shade', style: `--c:${fill}` });
    if (this.coord !== 'mesh_force') {
      this.shadeNote.replaceChildren();
      this.shadeNote.hidden = true;
      return;
    }
    this.shadeNote.hidden = false;
    switch (this.separation.source) {
      case 'separated':
        this.shadeNote.replaceChildren(
          'Shaded where the teeth are apart (output separated): ',
          swatch(SEPARATION_STD),
          ` P(apart) > ${SOME_APART}, `,
          swatch(SEPARATION_MEAN),
          ` P(apart) > ${MOST_APART}.`,
        );
        break;
      case 'mesh_force':
        this.shadeNote.replaceChildren(
          'Shaded where the teeth would separate: ',
          swatch(SEPARATION_STD),
          ' mean − std of the mesh force below 0, ',
          swatch(SEPARATION_MEAN),
          ' its mean below 0. Ask for output separated to see the probability that they are apart.',
        );
        break;
      default:
        this.shadeNote.replaceChildren(
          this.contact.backlash
            ? 'Backlash mesh: the mesh force is 0 while the teeth are apart (and below 0 only on back-side contact), so this plot cannot show where contact was lost; ask for output separated to see it shaded here.'
            : '',
        );
    }
  }

  redraw() {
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
    const t = this.store.overview.get(this.coord)?.t;
    if (w && t && t.length && w[0] <= t[0] && w[1] >= t[t.length - 1]) w = null;
    this.window = w;
    this.redraw();
  }

  zoomOut() {
    const t = this.store.overview.get(this.coord)?.t;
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
        const c = this.colour(s.label);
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

  fit(width: number) {
    if (this.meanPlot && Math.abs(this.meanPlot.width - width) > 2) {
      this.meanPlot.setSize({ width, height: MEAN_HEIGHT });
      this.stdPlot?.setSize({ width, height: STD_HEIGHT });
    }
  }
}

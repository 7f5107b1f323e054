// The density of one quantity of interest with the solvers overlaid (each histogram as a step over its own
// bin edges), the thresholds marked, and the exceedance probabilities read out: at each threshold, and at
// the cursor from the histograms.

import uPlot from 'uplot';
import { Quantity, SolverResult } from './api';
import { rulesX } from './plot-marks';
import { xAxis, yAxis } from './plot-axes';
import { QuantityInfo } from './qoi-table';
import { el, fmtNum, fmtPct, withAlpha } from './units';

const HEIGHT = 260;
const THRESHOLD_COLOUR = '#b3261e';

/** The histograms on one x grid (the union of their edges): each a step that is null outside its range. */
export function stepData(hists: Quantity['histogram'][], factor: number): { x: number[]; ys: (number | null)[][] } {
  const x = [...new Set(hists.flatMap((h) => h.edges.map((e) => e * factor)))].sort((a, b) => a - b);
  const ys = hists.map((h) => {
    const e = h.edges.map((v) => v * factor);
    const last = e.length - 1;
    let j = 0;
    return x.map((v) => {
      if (v < e[0] || v > e[last]) return null;
      if (v === e[last]) return 0;
      while (j < last - 1 && e[j + 1] <= v) j++;
      return h.density[j] / factor;
    });
  });
  return { x, ys };
}

/** `P(Q > x)` from a density histogram (x in the histogram's units). */
export function tailOf(h: Quantity['histogram'], x: number): number {
  let p = 0;
  for (let j = 0; j < h.density.length; j++) {
    const [a, b] = [h.edges[j], h.edges[j + 1]];
    if (x <= a) p += h.density[j] * (b - a);
    else if (x < b) p += h.density[j] * (b - x);
  }
  return p;
}

/** The central probabilities whose quantiles bound the range first shown. */
export const CENTRAL: [number, number] = [0.01, 0.99];
/** A solver whose central interval is this many times as wide as the narrowest solver's is left out of it. */
export const WIDER = 10;

/**
 * A solver's central interval: its quantiles at the reported probabilities nearest inside [0.01, 0.99] (the
 * outermost reported when none lies inside); null without quantiles.
 */
export function centralInterval(q: Quantity): [number, number] | null {
  const qs = Object.entries(q.quantiles)
    .map(([p, v]) => [Number(p), v] as [number, number])
    .filter(([p, v]) => Number.isFinite(p) && Number.isFinite(v))
    .sort((a, b) => a[0] - b[0]);
  if (!qs.length) return null;
  const inside = qs.filter(([p]) => p >= CENTRAL[0] - 1e-12 && p <= CENTRAL[1] + 1e-12);
  const use = inside.length ? inside : qs;
  return [Math.min(...use.map((e) => e[1])), Math.max(...use.map((e) => e[1]))];
}

/**
 * The x range first shown (in display units): the smallest 0.01 and the largest 0.99 quantile of the solvers
 * (the thresholds too), padded. A surrogate whose draws extrapolated far (its histogram spanning -12 to 12
 * while the others sit near 2) would squash the others, so a solver whose central interval is more than
 * WIDER times the narrowest one's is left out of it; the caption says how much of each solver's histogram
 * lies outside. The full range is a toggle (or a double-click) away.
 */
export function centralRange(qs: Quantity[], thresholds: number[], factor: number): { min: number; max: number; left: number[] } | null {
  const intervals = qs.map(centralInterval);
  const widths = intervals.filter((i): i is [number, number] => i !== null).map(([a, b]) => b - a);
  const narrowest = widths.length ? Math.min(...widths) : 0;
  const left: number[] = [];
  const v: number[] = [...thresholds];
  intervals.forEach((i, k) => {
    if (!i) return;
    // A width of zero (a deterministic quantity) admits only solvers of zero width, plus any within 1e-12.
    if (i[1] - i[0] > WIDER * narrowest + 1e-12 * Math.max(1, Math.abs(i[0]))) left.push(k);
    else v.push(i[0], i[1]);
  });
  if (!v.length) return null;
  const [lo, hi] = [Math.min(...v) * factor, Math.max(...v) * factor];
  const pad = (hi - lo) * 0.15 || Math.abs(lo) * 0.1 || 1;
  return { min: lo - pad, max: hi + pad, left };
}

/** The share of a density histogram's mass outside [lo, hi] (in the histogram's units). */
export function massOutside(h: Quantity['histogram'], lo: number, hi: number): number {
  let inside = 0;
  let total = 0;
  for (let j = 0; j < h.density.length; j++) {
    const [a, b] = [h.edges[j], h.edges[j + 1]];
    const m = h.density[j] * (b - a);
    total += m;
    const overlap = Math.max(0, Math.min(b, hi) - Math.max(a, lo));
    inside += b > a ? (m * overlap) / (b - a) : a >= lo && a <= hi ? m : 0;
  }
  return total > 0 ? Math.max(0, 1 - inside / total) : 0;
}

export class QoiPlot {
  readonly root: HTMLElement;
  private select = el('select', { 'data-testid': 'qoi-select' });
  private plotEl = el('div', { class: 'plot', 'data-testid': 'plot-qoi' });
  private readout = el('div', { class: 'legend', 'data-testid': 'qoi-legend' });
  private exceed = el('div', { class: 'exceedance', 'data-testid': 'qoi-exceedance' });
  private rangeNote = el('p', { class: 'hint range-note', 'data-testid': 'qoi-range-note' });
  private rangeToggle = el('button', { type: 'button', class: 'secondary small', 'data-testid': 'qoi-range-toggle' }, 'Full range');
  /** The central range of the quantity shown (display units), null when there is none. */
  private central: { min: number; max: number; left: number[] } | null = null;
  private full = false;
  /** Per shown solver, the share of its histogram outside the central range. */
  private outside: number[] = [];
  private plot: uPlot | null = null;
  private info: QuantityInfo;
  private drawnThresholds = 0;
  private shown: SolverResult[] = [];
  private width = 800;

  constructor(
    private readonly solvers: SolverResult[],
    private readonly infos: QuantityInfo[],
    private readonly colour: (label: string) => string,
  ) {
    this.info = infos[0];
    this.select.replaceChildren(...infos.map((q) => el('option', { value: q.label }, q.label)));
    this.select.addEventListener('change', () => this.show(this.select.value));
    this.rangeToggle.addEventListener('click', () => this.setFull(!this.full));
    this.root = el(
      'div',
      { class: 'qoi-plot' },
      el('div', { class: 'card-head' }, el('h3', {}, 'Distribution'), el('label', { class: 'inline' }, 'quantity ', this.select), this.rangeToggle),
      this.readout,
      this.plotEl,
      this.rangeNote,
      this.exceed,
      el('p', { class: 'hint' }, 'Each solver’s density histogram (40 bins over its own range); dashed red lines are the thresholds. Hover to read P(quantity > x) from the histograms; drag to zoom, double-click for every draw (or Full range).'),
    );
  }

  /** Draws the first quantity (call once the root is in the page, for its width). */
  start(width: number) {
    this.width = width;
    this.show(this.info.label);
  }

  destroy() {
    this.plot?.destroy();
  }

  inspect() {
    if (!this.plot) return null;
    const x = this.plot.data[0] as number[];
    const scale = this.plot.scales.x;
    return {
      quantity: this.info.label,
      points: x.length,
      series: this.plot.data.length - 1,
      thresholds: this.drawnThresholds,
      unit: this.info.unit,
      factor: this.info.factor,
      /** The x range shown, the data's, and the central one (display units). */
      range: { min: scale.min ?? null, max: scale.max ?? null, full: this.full },
      data: { min: x[0], max: x[x.length - 1] },
      central: this.central ? { min: this.central.min, max: this.central.max } : null,
      leftOut: this.central ? this.central.left.map((k) => this.shown[k].label) : [],
      outside: Object.fromEntries(this.shown.map((s, k) => [s.label, this.outside[k]])),
      rangeNote: this.rangeNote.textContent ?? '',
    };
  }

  show(label: string) {
    this.info = this.infos.find((q) => q.label === label) ?? this.infos[0];
    this.select.value = this.info.label;
    const f = this.info.factor;
    this.shown = this.solvers.filter((s) => s.quantities?.[this.info.label]);
    const qs = this.shown.map((s) => s.quantities![this.info.label]);
    const { x, ys } = stepData(
      qs.map((q) => q.histogram),
      f,
    );
    const thresholds = [...new Set(qs.flatMap((q) => q.exceedance.map((e) => e.threshold)))];
    this.central = x.length ? centralRange(qs, thresholds, f) : null;
    const unit = this.info.unit ? ` (${this.info.unit})` : '';
    const series: uPlot.Series[] = [{ label: this.info.label }];
    this.shown.forEach((s) => {
      const c = this.colour(s.label);
      series.push({ label: s.label, stroke: c, width: 1.6, fill: withAlpha(c, 0.1), paths: uPlot.paths.stepped!({ align: 1 }), points: { show: false }, spanGaps: false });
    });
    this.plot?.destroy();
    this.plot = new uPlot(
      {
        width: this.width,
        height: HEIGHT,
        series,
        legend: { show: false },
        cursor: { drag: { x: true, y: false, setScale: true } },
        scales: {
          x: { time: false },
          y: { range: (_u, _min, max) => [0, max > 0 ? max * 1.08 : 1] },
        },
        axes: [xAxis(`${this.info.label}${unit}`), yAxis(`density${this.info.unit ? ` (1/${this.info.unit})` : ''}`)],
        hooks: {
          draw: [(u) => (this.drawnThresholds = rulesX(u, thresholds.map((t) => ({ at: t * f, stroke: THRESHOLD_COLOUR, label: `> ${fmtNum(t * f)}` }))))],
          setCursor: [(u) => this.onCursor(u)],
          // A double-click shows every draw: the toggle and the caption follow.
          setScale: [(u, key) => key === 'x' && this.followScale(u)],
        },
      },
      [x, ...ys] as uPlot.AlignedData,
      this.plotEl,
    );
    // Set here, not in the `ready` hook: uPlot fires that inside its commit, and a scale set there waits for
    // the next commit (the histogram opened on every draw, squashed by a surrogate's far ones).
    this.plot.setScale('x', this.xRange(this.plot));
    // Measured against the range as drawn (the central one clipped to the data).
    const shown = this.xRangeShown();
    this.outside = qs.map((q) => massOutside(q.histogram, shown.min / f, shown.max / f));
    this.renderExceedance(qs, thresholds);
    this.renderRange();
    this.onCursor(null);
  }

  /** The x range to show: the central one, or every solver's edges (when asked, or when there is none). */
  private xRange(u: uPlot): { min: number; max: number } {
    const x = u.data[0] as number[];
    const all = { min: x[0], max: x[x.length - 1] };
    if (this.full || !this.central) return all;
    // Never wider than the data: the padding only where the data reach.
    return { min: Math.max(all.min, this.central.min), max: Math.min(all.max, this.central.max) };
  }

  /** Keeps `full` (and the caption) in step with a range set by uPlot itself (a double-click). */
  private followScale(u: uPlot) {
    const x = u.data[0] as number[];
    const { min, max } = u.scales.x;
    if (!x.length || min == null || max == null) return;
    const eps = 1e-9 * Math.max(1e-300, x[x.length - 1] - x[0]);
    const full = Math.abs(min - x[0]) <= eps && Math.abs(max - x[x.length - 1]) <= eps;
    if (full !== this.full && (full || this.central)) {
      this.full = full;
      this.renderRange();
    }
  }

  /** Shows every solver's whole histogram, or the central range. */
  setFull(full: boolean) {
    this.full = full;
    if (this.plot) this.plot.setScale('x', this.xRange(this.plot));
    this.renderRange();
  }

  /** The caption of the range: what it spans, and how much of each solver's histogram lies outside. */
  private renderRange() {
    const f = this.info.factor;
    const c = this.central;
    this.rangeToggle.textContent = this.full ? 'Central range' : 'Full range';
    this.rangeToggle.title = this.full ? 'the solvers’ 1 %–99 % quantiles' : 'every solver’s whole histogram';
    this.rangeToggle.hidden = !c;
    if (!c || this.full) {
      this.rangeNote.replaceChildren(c ? 'Full range: every solver’s whole histogram.' : '');
      return;
    }
    const shown = this.xRangeShown();
    const beyond = this.shown
      .map((s, k) => ({ label: s.label, share: this.outside[k] }))
      .filter((o) => o.share > 0)
      .map((o) => `${o.label} ${fmtPct(o.share)}`);
    const unit = this.info.unit ? ` ${this.info.unit}` : '';
    const leftOut = c.left.map((k) => this.shown[k].label);
    this.rangeNote.replaceChildren(
      `Opened on ${fmtNum(shown.min, 4)} to ${fmtNum(shown.max, 4)}${unit}, from the solvers’ ${CENTRAL[0]} and ${CENTRAL[1]} quantiles`,
      leftOut.length ? ` (not ${leftOut.join(', ')}: ${leftOut.length === 1 ? 'its' : 'their'} far wider spread would squash the others)` : '',
      '. ',
      beyond.length ? `Histogram mass outside it: ${beyond.join(', ')}. ` : 'Every histogram lies inside it. ',
      'Full range shows them whole.',
    );
  }

  private xRangeShown(): { min: number; max: number } {
    return this.plot ? this.xRange(this.plot) : { min: this.central?.min ?? 0, max: this.central?.max ?? 0 };
  }

  private renderExceedance(qs: Quantity[], thresholds: number[]) {
    const f = this.info.factor;
    if (!thresholds.length) {
      this.exceed.replaceChildren(el('p', { class: 'hint' }, 'No thresholds for this quantity (set quantities[].thresholds in the spec).'));
      return;
    }
    this.exceed.replaceChildren(
      ...thresholds
        .sort((a, b) => a - b)
        .map((t) =>
          el(
            'div',
            { class: 'exceed-row', 'data-threshold': String(t) },
            el('span', { class: 'exceed-name' }, `P(${this.info.label} > ${fmtNum(t * f)}${this.info.unit ? ' ' + this.info.unit : ''})`),
            ...this.shown.map((s, k) => {
              const e = qs[k].exceedance.find((x) => x.threshold === t);
              return el(
                'span',
                { class: 'exceed-value', 'data-solver': s.label, 'data-value': e ? String(e.probability) : '' },
                el('span', { class: 'swatch', style: `--c:${this.colour(s.label)}` }),
                `${s.label} `,
                el('strong', {}, e ? fmtPct(e.probability) : '–'),
                e?.ci95 ? el('span', { class: 'ci' }, ` [${fmtPct(e.ci95[0])}, ${fmtPct(e.ci95[1])}]`) : null,
              );
            }),
          ),
        ),
    );
  }

  private onCursor(u: uPlot | null) {
    const left = u?.cursor.left;
    const x = u && left !== undefined && left >= 0 ? u.posToVal(left, 'x') : null;
    const f = this.info.factor;
    this.readout.replaceChildren(
      ...this.shown.map((s) => {
        const h = s.quantities![this.info.label].histogram;
        return el(
          'span',
          { class: 'legend-item static' },
          el('span', { class: 'swatch', style: `--c:${this.colour(s.label)}` }),
          el('span', { class: 'legend-label' }, s.label),
          x === null ? null : el('span', { class: 'legend-value' }, `P(> ${fmtNum(x)}) ≈ ${fmtPct(tailOf(h, x / f))}`),
        );
      }),
    );
  }

  fit(width: number) {
    this.width = width;
    if (this.plot && Math.abs(this.plot.width - width) > 2) this.plot.setSize({ width, height: HEIGHT });
  }
}

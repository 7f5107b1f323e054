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

/**
 * The x range first shown: the span of every solver's reported quantiles (1 % to 99 % by default) and the
 * thresholds, padded; a surrogate's far draws would otherwise squash the others. Double-click shows them all.
 */
export function centralRange(qs: Quantity[], thresholds: number[], factor: number): { min: number; max: number } | null {
  const v = [...qs.flatMap((q) => Object.values(q.quantiles)), ...thresholds].map((x) => x * factor);
  if (!v.length) return null;
  const [lo, hi] = [Math.min(...v), Math.max(...v)];
  const pad = (hi - lo) * 0.15 || Math.abs(lo) * 0.1 || 1;
  return { min: lo - pad, max: hi + pad };
}

export class QoiPlot {
  readonly root: HTMLElement;
  private select = el('select', { 'data-testid': 'qoi-select' });
  private plotEl = el('div', { class: 'plot', 'data-testid': 'plot-qoi' });
  private readout = el('div', { class: 'legend', 'data-testid': 'qoi-legend' });
  private exceed = el('div', { class: 'exceedance', 'data-testid': 'qoi-exceedance' });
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
    this.root = el(
      'div',
      { class: 'qoi-plot' },
      el('div', { class: 'card-head' }, el('h3', {}, 'Distribution'), el('label', { class: 'inline' }, 'quantity ', this.select)),
      this.readout,
      this.plotEl,
      this.exceed,
      el('p', { class: 'hint' }, 'Each solver’s density histogram (40 bins over its own range); dashed red lines are the thresholds. Hover to read P(quantity > x) from the histograms; drag to zoom, double-click for every draw.'),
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
    return this.plot
      ? { quantity: this.info.label, points: this.plot.data[0].length, series: this.plot.data.length - 1, thresholds: this.drawnThresholds, unit: this.info.unit }
      : null;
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
          ready: [(u) => u.setScale('x', centralRange(qs, thresholds, f) ?? { min: x[0], max: x[x.length - 1] })],
        },
      },
      [x, ...ys] as uPlot.AlignedData,
      this.plotEl,
    );
    this.renderExceedance(qs, thresholds);
    this.onCursor(null);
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

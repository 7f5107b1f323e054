// The adaptive solver's partition on a parameter axis: where it refined (element boundaries) and each
// element's share of the error estimate, with its bookkeeping and the heaviest elements in a table.

import uPlot from 'uplot';
import { Element, SolverResult } from './api';
import { rulesX, shadeX } from './plot-marks';
import { xAxis, yAxis } from './plot-axes';
import { el, fmtNum, fmtPct, withAlpha } from './units';

const HEIGHT = 220;
const TOP_ELEMENTS = 8;

/**
 * The share of the error estimate in each slab between consecutive element boundaries on axis `k`: each
 * element's share spread evenly over its width there (with one parameter, a slab is an element).
 */
export function errorShares(elements: Element[], k: number): { x: number[]; share: number[] } {
  const total = elements.reduce((s, e) => s + e.indicator, 0);
  const x = [...new Set(elements.flatMap((e) => e.bounds[k]))].sort((a, b) => a - b);
  const share = x.slice(0, -1).map((a, i) => {
    const b = x[i + 1];
    let s = 0;
    for (const e of elements) {
      const [lo, hi] = e.bounds[k];
      const overlap = Math.min(b, hi) - Math.max(a, lo);
      if (overlap > 0 && hi > lo) s += (e.indicator / (total || 1)) * (overlap / (hi - lo));
    }
    return s;
  });
  return { x, share };
}

export class AdaptiveView {
  readonly root = el('div', { class: 'adaptive-view', 'data-testid': 'adaptive' });
  private plots: { solver: string; plot: uPlot; boundaries: number }[] = [];

  constructor(
    private readonly solvers: SolverResult[],
    private readonly parameters: string[],
    private readonly colour: (label: string) => string,
  ) {}

  /** Draws each adaptive solver's partition on the first parameter's axis (call once the root is in the page). */
  start(width: number) {
    for (const s of this.solvers) {
      const elements = s.elements ?? [];
      if (!elements.length) continue;
      const k = 0;
      const parameter = this.parameters[k] ?? 'parameter 1';
      const { x, share } = errorShares(elements, k);
      const c = this.colour(s.label);
      const excluded = elements.filter((e) => e.excluded).map((e) => ({ from: e.bounds[k][0], to: e.bounds[k][1], fill: 'rgba(120,120,120,0.18)' }));
      const plotEl = el('div', { class: 'plot', 'data-testid': 'plot-adaptive', 'data-solver': s.label });
      const entry = { solver: s.label, plot: null as unknown as uPlot, boundaries: 0 };
      this.root.append(
        el(
          'h3',
          { class: 'plot-title' },
          el('span', { class: 'coord' }, s.label),
          ` elements on ${parameter} `,
          el('span', { class: 'sub' }, `— each bar one element's share of the error estimate; thin lines are the element boundaries${this.parameters.length > 1 ? ' (elements projected onto this axis)' : ''}`),
        ),
        plotEl,
        this.summary(s, elements),
      );
      entry.plot = new uPlot(
        {
          width,
          height: HEIGHT,
          series: [{ label: parameter }, { label: 'share of the error', stroke: c, width: 1.4, fill: withAlpha(c, 0.25), paths: uPlot.paths.stepped!({ align: 1 }), points: { show: false } }],
          legend: { show: false },
          cursor: { drag: { x: true, y: false } },
          scales: { x: { time: false }, y: { range: (_u, _min, max) => [0, max > 0 ? max * 1.1 : 1] } },
          axes: [xAxis(`${parameter} (its own units)`), yAxis('share of the error')],
          hooks: {
            drawClear: [(u) => shadeX(u, excluded)],
            draw: [(u) => (entry.boundaries = rulesX(u, x.map((at) => ({ at, stroke: 'rgba(40,50,70,0.35)', dash: [] }))))],
          },
        },
        [x, [...share, 0]] as uPlot.AlignedData,
        plotEl,
      );
      this.plots.push(entry);
    }
  }

  private summary(s: SolverResult, elements: Element[]): HTMLElement {
    const a = s.adaptive;
    const total = elements.reduce((t, e) => t + e.indicator, 0) || 1;
    const top = [...elements].sort((p, q) => q.indicator - p.indicator).slice(0, TOP_ELEMENTS);
    const facts = a
      ? `${a.converged ? 'converged' : 'did not converge within its run budget'}; ${a.elements.toLocaleString()} elements; germs truncated at |ξ| = ${fmtNum(a.truncation)} (tail probability ${fmtNum(a.tail_probability, 2)}); excluded probability ${fmtNum(a.excluded_probability, 2)}`
      : `${elements.length} elements`;
    return el(
      'div',
      { class: 'adaptive-summary' },
      el('p', { class: 'hint', 'data-testid': 'adaptive-facts' }, facts),
      el(
        'div',
        { class: 'table-wrap' },
        el(
          'table',
          { class: 'errors' },
          el('thead', {}, el('tr', {}, ...this.parameters.map((p) => el('th', {}, p)), el('th', { class: 'num' }, 'probability'), el('th', { class: 'num' }, 'share of the error'), el('th', {}, ''))),
          el(
            'tbody',
            {},
            ...top.map((e) =>
              el(
                'tr',
                { 'data-indicator': String(e.indicator) },
                ...e.bounds.map(([lo, hi]) => el('td', {}, `${fmtNum(lo, 6)} – ${fmtNum(hi, 6)}`)),
                el('td', { class: 'num' }, fmtNum(e.probability, 3)),
                el('td', { class: 'num' }, fmtPct(e.indicator / total)),
                el('td', {}, e.excluded ? el('span', { class: 'tag' }, 'excluded') : ''),
              ),
            ),
          ),
        ),
      ),
      elements.length > TOP_ELEMENTS ? el('p', { class: 'hint' }, `The ${TOP_ELEMENTS} elements with the largest share of ${elements.length}; all are in the JSON download.`) : '',
    );
  }

  inspect() {
    return this.plots.map((p) => ({ solver: p.solver, points: p.plot.data[0].length, boundaries: p.boundaries }));
  }

  destroy() {
    for (const p of this.plots) p.plot.destroy();
  }

  fit(width: number) {
    for (const p of this.plots) if (Math.abs(p.plot.width - width) > 2) p.plot.setSize({ width, height: HEIGHT });
  }
}

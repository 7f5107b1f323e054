// The stability solver's Floquet maps: the largest multiplier modulus against each scanned parameter's value,
// the unstable intervals (modulus above 1) shaded, their probability, and the direct-integration checks.

import uPlot from 'uplot';
import { SolverResult, StabilityMap } from './api';
import { ruleY, shadeX } from './plot-marks';
import { xAxis, yAxis } from './plot-axes';
import { el, fmtNum, fmtPct, withAlpha } from './units';

const HEIGHT = 280;

/** Every map of the solvers, by parameter: the first uncertain parameter's, then the others'. */
export function mapsByParameter(solvers: SolverResult[]): Map<string, { solver: SolverResult; map: StabilityMap }[]> {
  const out = new Map<string, { solver: SolverResult; map: StabilityMap }[]>();
  for (const s of solvers) {
    for (const map of [s.stability, ...(s.stability_others ?? [])]) {
      if (!map) continue;
      if (!out.has(map.parameter)) out.set(map.parameter, []);
      out.get(map.parameter)!.push({ solver: s, map });
    }
  }
  return out;
}

/** The maps on one x grid (the union of their values); a map is null where it has no value. */
export function alignMaps(maps: StabilityMap[]): { x: number[]; ys: (number | null)[][] } {
  const x = [...new Set(maps.flatMap((m) => m.values))].sort((a, b) => a - b);
  const ys = maps.map((m) => {
    const at = new Map(m.values.map((v, i) => [v, m.max_multiplier[i]]));
    return x.map((v) => at.get(v) ?? null);
  });
  return { x, ys };
}

export class StabilityView {
  readonly root = el('div', { class: 'stability-view', 'data-testid': 'stability' });
  private plots: { parameter: string; plot: uPlot; shaded: number; unitLine: boolean }[] = [];

  constructor(
    private readonly solvers: SolverResult[],
    private readonly colour: (label: string) => string,
  ) {}

  /** Draws every map (call once the root is in the page, for its width). */
  start(width: number) {
    for (const [parameter, entries] of mapsByParameter(this.solvers)) {
      const plotEl = el('div', { class: 'plot', 'data-testid': 'plot-stability', 'data-parameter': parameter });
      const { x, ys } = alignMaps(entries.map((e) => e.map));
      const shades = entries.flatMap(({ solver, map }) => map.unstable_intervals.map(([from, to]) => ({ from, to, fill: withAlpha(this.colour(solver.label), 0.16) })));
      const entry = { parameter, plot: null as unknown as uPlot, shaded: 0, unitLine: false };
      const series: uPlot.Series[] = [{ label: parameter }];
      for (const { solver } of entries) series.push({ label: solver.label, stroke: this.colour(solver.label), width: 1.5, points: { show: false }, spanGaps: true });
      const first = entries.length === 1 ? ` (${entries[0].solver.label})` : '';
      this.root.append(
        el('h3', { class: 'plot-title' }, el('span', { class: 'coord' }, 'max |Floquet multiplier|'), ` against ${parameter}${first} `, el('span', { class: 'sub' }, '— above 1 (shaded) the periodic response is unstable')),
        plotEl,
        this.summary(parameter, entries),
      );
      entry.plot = new uPlot(
        {
          width,
          height: HEIGHT,
          series,
          legend: { show: false },
          cursor: { drag: { x: true, y: false } },
          scales: {
            x: { time: false },
            y: { range: (_u, min, max) => [Math.min(min, 0.98), Math.max(max, 1.02) + (Math.max(max, 1.02) - Math.min(min, 0.98)) * 0.04] },
          },
          axes: [xAxis(`${parameter} (its own units)`), yAxis('max |multiplier|')],
          hooks: {
            drawClear: [
              (u) => {
                shadeX(u, shades);
                entry.shaded = shades.length;
              },
            ],
            draw: [(u) => (entry.unitLine = ruleY(u, { at: 1, stroke: '#b3261e', label: '|multiplier| = 1' }))],
          },
        },
        [x, ...ys] as uPlot.AlignedData,
        plotEl,
      );
      this.plots.push(entry);
    }
  }

  private summary(parameter: string, entries: { solver: SolverResult; map: StabilityMap }[]): HTMLElement {
    return el(
      'div',
      { class: 'stability-summary' },
      ...entries.map(({ solver, map }) =>
        el(
          'div',
          { class: 'stability-row', 'data-solver': solver.label, 'data-parameter': parameter },
          el('span', { class: 'swatch', style: `--c:${this.colour(solver.label)}` }),
          el('strong', {}, solver.label),
          ' P(unstable) = ',
          el('span', { class: 'big-number', 'data-testid': 'probability-unstable', 'data-value': String(map.probability_unstable) }, fmtPct(map.probability_unstable)),
          map.unstable_intervals.length
            ? ` on ${map.unstable_intervals.map(([a, b]) => `[${fmtNum(a, 5)}, ${fmtNum(b, 5)}]`).join(', ')}`
            : ` (stable over the scan ${fmtNum(map.range[0], 4)} – ${fmtNum(map.range[1], 4)})`,
          ...map.checks.map((c) =>
            el(
              'div',
              { class: 'hint' },
              `check at ${fmtNum(c.value, 6)}: multiplier ${fmtNum(c.multiplier, 6)} (Newmark ${fmtNum(c.newmark_multiplier, 6)}); a long run grows ×${fmtNum(c.integrated, 6)} per period`,
            ),
          ),
        ),
      ),
    );
  }

  inspect() {
    return this.plots.map((p) => ({ parameter: p.parameter, points: p.plot.data[0].length, series: p.plot.data.length - 1, shaded: p.shaded, unitLine: p.unitLine }));
  }

  destroy() {
    for (const p of this.plots) p.plot.destroy();
  }

  fit(width: number) {
    for (const p of this.plots) if (Math.abs(p.plot.width - width) > 2) p.plot.setSize({ width, height: HEIGHT });
  }
}

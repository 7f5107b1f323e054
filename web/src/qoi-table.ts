// The quantities of interest side by side: for each quantity a table with one column per solver (mean, std,
// quantiles, exceedance probabilities with their 95 % intervals where the method has them, and where the
// distribution came from).

import { Quantity, SolverResult, Spec } from './api';
import { el, fmtNum, fmtPct, prefixed, quantityUnit } from './units';

export interface QuantityInfo {
  label: string;
  /** The output it is a statistic of (`dte`), or `dynamic_factor` / `contact_loss`. */
  output: string;
  /** Display unit and the factor from SI to it. */
  unit: string;
  factor: number;
}

/** Every quantity label of the result, in the order the solvers list them. */
export function quantityLabels(solvers: SolverResult[]): string[] {
  const seen = new Set<string>();
  for (const s of solvers) for (const k of Object.keys(s.quantities ?? {})) seen.add(k);
  return [...seen];
}

/** What a label measures, from the spec (or from the default label's form `rms(dte)`), with a display unit. */
export function quantityInfo(label: string, spec: Spec | undefined, solvers: SolverResult[]): QuantityInfo {
  const q = spec?.quantities?.find((x) => (x.label ?? defaultLabel(x)) === label);
  const output = q?.output ?? /^\w+\((\w+)\)$/.exec(label)?.[1] ?? label;
  let maxAbs = 0;
  for (const s of solvers) {
    const d = s.quantities?.[label];
    if (d) maxAbs = Math.max(maxAbs, Math.abs(d.mean) + d.std);
  }
  const { unit, factor } = prefixed(quantityUnit(output), maxAbs);
  return { label, output, unit, factor };
}

const defaultLabel = (q: { output: string; statistic?: string }) => (q.statistic ? `${q.statistic}(${q.output})` : q.output);

const interval = (ci: [number, number] | undefined, f: (v: number) => string) =>
  ci ? el('span', { class: 'ci', title: '95 % interval' }, `[${f(ci[0])}, ${f(ci[1])}]`) : null;

/** One row of a quantity's table: a name and, per solver, a value (raw in data-value) and maybe an interval. */
function row(stat: string, name: string | Node, solvers: string[], columns: Quantity[], pick: (q: Quantity) => { v: number; ci?: [number, number]; text: string; ciText?: (v: number) => string } | null) {
  return el(
    'tr',
    { 'data-stat': stat },
    el('th', { scope: 'row' }, name),
    ...columns.map((q, k) => {
      const cell = pick(q);
      if (!cell) return el('td', { class: 'num missing', 'data-solver': solvers[k] }, '–');
      return el('td', { class: 'num', 'data-solver': solvers[k], 'data-value': String(cell.v) }, el('span', { class: 'v' }, cell.text), cell.ci && cell.ciText ? interval(cell.ci, cell.ciText) : null);
    }),
  );
}

/** The tables of every quantity; `solvers` are those that report quantities. */
export function renderQoiTables(solvers: SolverResult[], infos: QuantityInfo[], colour: (label: string) => string): HTMLElement {
  const root = el('div', { class: 'qoi-tables', 'data-testid': 'qoi-tables' });
  for (const info of infos) {
    const cols = solvers.filter((s) => s.quantities?.[info.label]);
    const qs = cols.map((s) => s.quantities![info.label]);
    const names = cols.map((s) => s.label);
    const num = (v: number) => fmtNum(v * info.factor, 4);
    const probabilities = [...new Set(qs.flatMap((q) => Object.keys(q.quantiles)))].sort((a, b) => Number(a) - Number(b));
    const thresholds = [...new Set(qs.flatMap((q) => q.exceedance.map((e) => e.threshold)))].sort((a, b) => a - b);
    const head = el(
      'tr',
      {},
      el('th', { class: 'qoi-name' }, el('span', { class: 'coord' }, info.label), info.unit ? el('span', { class: 'sub' }, ` ${info.unit}`) : null),
      ...cols.map((s) => el('th', { class: 'num', 'data-solver': s.label }, el('span', { class: 'swatch', style: `--c:${colour(s.label)}` }), s.label)),
    );
    const rows = [
      row('mean', 'mean', names, qs, (q) => ({ v: q.mean, text: num(q.mean) })),
      row('std', 'std', names, qs, (q) => ({ v: q.std, text: num(q.std) })),
      ...probabilities.map((p) =>
        row(`q:${p}`, `${fmtQuantile(p)} quantile`, names, qs, (q) =>
          q.quantiles[p] === undefined ? null : { v: q.quantiles[p], text: num(q.quantiles[p]), ci: q.quantiles_ci95?.[p], ciText: num },
        ),
      ),
      ...thresholds.map((t) =>
        row(`p:${t}`, el('span', {}, 'P(> ', el('strong', {}, num(t)), ')'), names, qs, (q) => {
          const e = q.exceedance.find((x) => x.threshold === t);
          return e ? { v: e.probability, text: fmtPct(e.probability), ci: e.ci95, ciText: fmtPct } : null;
        }),
      ),
      el(
        'tr',
        { 'data-stat': 'from', class: 'from' },
        el('th', { scope: 'row' }, 'from'),
        ...qs.map((q, k) => el('td', { class: 'num', 'data-solver': names[k], 'data-value': q.from, 'data-draws': String(q.draws) }, `${q.from === 'samples' ? 'samples' : 'surrogate draws'} · ${q.draws.toLocaleString()}`)),
      ),
    ];
    root.append(
      el(
        'div',
        { class: 'table-wrap qoi', 'data-quantity': info.label, 'data-factor': String(info.factor) },
        el('table', { class: 'qoi-table' }, el('thead', {}, head), el('tbody', {}, ...rows)),
      ),
    );
  }
  root.append(
    el(
      'p',
      { class: 'hint' },
      'Monte Carlo takes the distribution from its samples, with 95 % intervals (order statistics for the quantiles, Wilson for the exceedances); the other methods from draws of their surrogate, whose own error the intervals do not include.',
    ),
  );
  return root;
}

/** `0.05` as `5 %`, `0.999` as `99.9 %`. */
const fmtQuantile = (p: string) => `${Number((Number(p) * 100).toPrecision(6))} %`;

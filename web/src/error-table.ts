// The error table: each solver's relative L2 distance from a reference solver, over every time point of one
// coordinate, next to the solver's own estimate.

import { JobResult, SolverResult } from './api';
import { el, fmtPct, fmtSeconds } from './units';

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

export class ErrorTable {
  readonly root: HTMLElement;
  private select = el('select', { 'data-testid': 'reference' });
  private table = el('div', { class: 'table-wrap', 'data-testid': 'error-table' });
  ref = '';

  constructor(
    private readonly onChange: () => void,
    private readonly colour: (label: string) => string,
  ) {
    this.select.addEventListener('change', () => {
      this.ref = this.select.value;
      this.onChange();
    });
    this.root = el(
      'div',
      { class: 'errors-card' },
      el('div', { class: 'card-head' }, el('h3', {}, 'Error against a reference'), el('label', { class: 'inline' }, 'reference solver ', this.select)),
      this.table,
    );
  }

  /** Offers `solvers` (those with series) as references and picks the default one. */
  setSolvers(solvers: SolverResult[]) {
    this.ref = defaultReference(solvers);
    this.select.replaceChildren(...solvers.map((s) => el('option', { value: s.label, selected: s.label === this.ref }, s.label)));
  }

  /** The table of `coord` from `res`; `full` says whether `res` holds every time point. */
  render(res: JobResult, coord: string, full: boolean) {
    const ref = res.solvers.find((s) => s.label === this.ref);
    const refSeries = ref?.series[coord];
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
    const rows = res.solvers
      .filter((s) => s.series[coord])
      .map((s) => {
      const r = s.series[coord];
      const isRef = s.label === this.ref;
      const em = !isRef && r && refSeries ? relL2(r.mean, refSeries.mean) : null;
      const es = !isRef && r && refSeries ? relL2(r.std, refSeries.std) : null;
      const runs = s.method === 'mc' ? `${(s.samples ?? s.runs ?? 0).toLocaleString()} samples` : s.runs !== undefined ? s.runs.toLocaleString() : '–';
      return el(
        'tr',
        { class: isRef ? 'ref' : '', 'data-label': s.label },
        el('td', {}, el('span', { class: 'swatch', style: `--c:${this.colour(s.label)}` }), s.label, isRef ? el('span', { class: 'tag' }, 'reference') : null),
        el('td', {}, s.method),
        el('td', { class: 'num' }, runs),
        el('td', { class: 'num' }, fmtSeconds(s.elapsed_s)),
        el('td', { class: `num ${grade(em)}` }, isRef ? '—' : fmtPct(em)),
        el('td', { class: `num ${grade(es)}` }, isRef ? '—' : fmtPct(es)),
        el('td', { class: 'num' }, s.error_estimate !== undefined && s.error_estimate !== null ? fmtPct(s.error_estimate) : '–'),
      );
    });
    const notes: HTMLElement[] = [
      el(
        'p',
        { class: 'hint' },
        `Relative L2 error of ${coord} against ${this.ref}, over ${full ? `all ${res.t.length.toLocaleString()} time points` : `the ${res.t.length.toLocaleString()}-point overview (full series loading…)`}. Green below 1 %, amber below 10 %, red above.`,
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
    this.table.replaceChildren(el('table', { class: 'errors' }, el('thead', {}, head), el('tbody', {}, ...rows)), ...notes);
  }
}

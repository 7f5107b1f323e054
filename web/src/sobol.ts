// Sobol indices as bars: per parameter, each solver's first-order and total index side by side, with the
// Monte Carlo 95 % intervals as error bars, for one output series or quantity at a time.

import { Indices, SolverResult } from './api';
import { el, fmtNum, withAlpha } from './units';

type Kind = 'first_order' | 'total';
const KINDS: [Kind, string, string][] = [
  ['first_order', 'S', 'first-order index: the share of the variance explained by this parameter alone'],
  ['total', 'T', 'total index: the share that involves this parameter, interactions included'],
];

/** The keys the picker offers: `o:x1` for an output, `q:rms(dte)` for a quantity, in the solvers' order. */
export function sobolKeys(solvers: SolverResult[]): string[] {
  const keys = new Set<string>();
  for (const s of solvers) for (const k of Object.keys(s.sensitivity?.outputs ?? {})) keys.add(`o:${k}`);
  for (const s of solvers) for (const k of Object.keys(s.sensitivity?.quantities ?? {})) keys.add(`q:${k}`);
  return [...keys];
}

function indicesOf(s: SolverResult, key: string): Indices | undefined {
  const name = key.slice(2);
  return key.startsWith('o:') ? s.sensitivity?.outputs[name] : s.sensitivity?.quantities?.[name];
}

export class SobolView {
  readonly root: HTMLElement;
  private select = el('select', { 'data-testid': 'sobol-select' });
  private body = el('div', { class: 'sobol-body', 'data-testid': 'sobol' });
  private key: string;

  constructor(
    private readonly solvers: SolverResult[],
    private readonly colour: (label: string) => string,
  ) {
    const keys = sobolKeys(solvers);
    this.key = keys[0];
    const group = (prefix: string, name: string) =>
      el('optgroup', { label: name }, ...keys.filter((k) => k.startsWith(prefix)).map((k) => el('option', { value: k }, k.slice(2))));
    this.select.replaceChildren(group('o:', 'output series'), group('q:', 'quantities of interest'));
    this.select.addEventListener('change', () => this.show(this.select.value));
    this.root = el(
      'div',
      { class: 'sobol-view' },
      el('div', { class: 'card-head' }, el('h3', {}, 'Sensitivity: Sobol indices'), el('label', { class: 'inline' }, 'of ', this.select)),
      this.body,
      el(
        'p',
        { class: 'hint' },
        'S (solid): first-order index, the variance share of the parameter alone; T (light): total index, interactions included. Black whiskers: Monte Carlo 95 % intervals. Series indices aggregate the variance over the whole time grid.',
      ),
    );
    this.show(this.key);
  }

  inspect() {
    const bars = [...this.body.querySelectorAll<HTMLElement>('.sobol-bar')];
    return { key: this.key, bars: bars.length, whiskers: this.body.querySelectorAll('.sobol-err').length };
  }

  show(key: string) {
    this.key = key;
    this.select.value = key;
    const have = this.solvers.map((s) => [s, indicesOf(s, key)] as const).filter((x): x is readonly [SolverResult, Indices] => !!x[1]);
    const parameters = this.solvers.find((s) => s.sensitivity)?.sensitivity?.parameters ?? [];
    // The scale covers [0, 1] and any index or interval end outside it (indices are not clipped).
    let lo = 0;
    let hi = 1;
    for (const [, ix] of have) {
      for (const v of [...ix.first_order, ...ix.total, ...(ix.first_order_ci95 ?? []).flat(), ...(ix.total_ci95 ?? []).flat()]) {
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
    const pos = (v: number) => `${(((v - lo) / (hi - lo)) * 100).toFixed(3)}%`;
    const span = (a: number, b: number) => `left:${pos(Math.min(a, b))};width:${(((Math.abs(b - a)) / (hi - lo)) * 100).toFixed(3)}%`;
    const groups = parameters.map((p, i) =>
      el(
        'div',
        { class: 'sobol-param', 'data-parameter': p },
        el('div', { class: 'sobol-param-name' }, p),
        ...have.map(([s, ix]) =>
          el(
            'div',
            { class: 'sobol-solver', 'data-solver': s.label },
            el('span', { class: 'sobol-solver-name' }, el('span', { class: 'swatch', style: `--c:${this.colour(s.label)}` }), s.label),
            ...KINDS.map(([kind, short, title]) => {
              const v = ix[kind][i];
              const ci = ix[`${kind}_ci95` as const]?.[i];
              const c = this.colour(s.label);
              return el(
                'div',
                { class: 'sobol-line', title },
                el('span', { class: 'sobol-kind' }, short),
                el(
                  'div',
                  { class: 'sobol-track' },
                  lo < 0 ? el('span', { class: 'sobol-zero', style: `left:${pos(0)}` }) : null,
                  el('span', {
                    class: `sobol-bar ${kind}`,
                    style: `${span(0, v)};background:${kind === 'total' ? withAlpha(c, 0.35) : c}`,
                    'data-solver': s.label,
                    'data-parameter': p,
                    'data-kind': kind,
                    'data-value': String(v),
                    'data-ci': ci ? `${ci[0]},${ci[1]}` : undefined,
                  }),
                  ci ? el('span', { class: 'sobol-err', style: span(ci[0], ci[1]) }) : null,
                ),
                el('span', { class: 'sobol-value' }, fmtNum(v, 3), ci ? el('span', { class: 'ci' }, ` [${fmtNum(ci[0], 2)}, ${fmtNum(ci[1], 2)}]`) : null),
              );
            }),
          ),
        ),
      ),
    );
    const missing = this.solvers.filter((s) => !indicesOf(s, key)).map((s) => s.label);
    this.body.replaceChildren(
      ...groups,
      missing.length ? el('p', { class: 'hint' }, `No indices of ${key.slice(2)} from ${missing.join(', ')}.`) : '',
    );
  }
}

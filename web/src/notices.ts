// The solvers' warnings at the top of the result: contact loss first and prominent (the numbers are then
// outside the linear mesh's validity), the other caveats below it.

import { SolverResult } from './api';
import { el, fmtPct } from './units';

/** `P(contact_loss > 0)` stated by a contact-loss warning, or null for another warning. */
export function contactProbability(warning: string): number | null {
  const m = /^contact loss: P\(contact_loss > 0\) = ([0-9.eE+-]+)/.exec(warning);
  return m ? Number(m[1]) : null;
}

/** The warnings of every solver; empty when there are none. */
export function renderNotices(solvers: SolverResult[], colour: (label: string) => string): HTMLElement {
  const contact: HTMLElement[] = [];
  const other: HTMLElement[] = [];
  const swatch = (label: string) => el('span', { class: 'swatch', style: `--c:${colour(label)}` });
  for (const s of solvers) {
    for (const w of s.warnings ?? []) {
      const p = contactProbability(w);
      if (p !== null) {
        contact.push(
          el(
            'li',
            { 'data-solver': s.label, 'data-probability': String(p), title: w },
            swatch(s.label),
            el('strong', {}, s.label),
            ': ',
            el('span', { class: 'big-number' }, fmtPct(p)),
            ' of the probability loses tooth contact in the steady-state window',
          ),
        );
      } else {
        other.push(el('li', { 'data-solver': s.label }, swatch(s.label), el('strong', {}, s.label), `: ${w}`));
      }
    }
  }
  const root = el('div', { class: 'notices', 'data-testid': 'notices' });
  if (contact.length) {
    root.append(
      el(
        'div',
        { class: 'alert contact-loss', role: 'alert', 'data-testid': 'contact-loss' },
        el('div', { class: 'alert-title' }, 'Teeth separate: contact loss'),
        el('ul', {}, ...contact),
        el(
          'p',
          {},
          'The linear mesh lets the mesh force go below zero where real teeth would separate, so these results are outside the model’s validity there. See the contact_loss quantity and the mesh_force plot; model.mesh_contact = "backlash" represents the separation.',
        ),
      ),
    );
  }
  if (other.length) root.append(el('div', { class: 'warnings-list', 'data-testid': 'warnings' }, el('div', { class: 'alert-title' }, 'Caveats'), el('ul', {}, ...other)));
  return root;
}

// The result view of one succeeded job: the coordinate picker, the series plots (series-plots.ts), the error
// table against a reference solver (error-table.ts), and the downloads.

import { csvUrl, Job, resultUrl } from './api';
import { download, getToken } from './auth';
import { ErrorTable } from './error-table';
import { SeriesPlots } from './series-plots';
import { SeriesStore } from './series-store';
import { COORDS, describe, el } from './units';

export class ResultView {
  readonly root: HTMLElement;
  private job: Job;
  private outputs: string[];
  private coord: string;
  private store: SeriesStore;
  private plots: SeriesPlots;
  private errors: ErrorTable;
  private resize: ResizeObserver;
  private destroyed = false;
  /** The coordinate the plots show now. */
  private plotted = '';

  private coordBar = el('div', { class: 'segmented', role: 'tablist', 'aria-label': 'coordinate' });
  private status = el('div', { class: 'result-status' });

  constructor(job: Job) {
    this.job = job;
    const spec = job.spec ?? {};
    this.outputs = spec.outputs && spec.outputs.length ? spec.outputs : [...COORDS];
    this.coord = this.outputs[0];
    this.store = new SeriesStore(job.id, this.expectedPoints(), (coord) => {
      if (this.destroyed || coord !== this.coord) return;
      this.renderTable();
      this.plots.redraw();
    });
    this.plots = new SeriesPlots(this.store, `gearuq-${job.id}`);
    this.errors = new ErrorTable(() => this.renderTable());
    this.root = el('div', { class: 'result-body' });
    this.resize = new ResizeObserver(() => this.plots.fit(this.width()));
    this.layout();
    void this.load();
  }

  destroy() {
    this.destroyed = true;
    this.resize.disconnect();
    this.plots.destroy();
    this.root.remove();
  }

  /** For the end-to-end test: what the plots hold. */
  inspect() {
    const { window, mean, std } = this.plots.inspect();
    return { coord: this.plotted, reference: this.errors.ref, window, mean, std };
  }

  setWindow(w: [number, number] | null) {
    this.plots.setWindow(w);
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
    const reset = el('button', { type: 'button', class: 'secondary small', title: 'show the whole time span (or double-click a plot)' }, 'Reset zoom');
    reset.addEventListener('click', () => this.plots.setWindow(null));
    const out = el('button', { type: 'button', class: 'secondary small', title: 'zoom out by 2' }, 'Zoom out');
    out.addEventListener('click', () => this.plots.zoomOut());

    const controls = el(
      'div',
      { class: 'controls' },
      el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Coordinate'), this.coordBar), downloads),
      el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Time window'), this.plots.zoomNote, out, reset)),
    );
    const p = this.plots;
    const plots = el(
      'div',
      { class: 'plots' },
      p.legend,
      p.meanTitle,
      p.meanEl,
      p.stdTitle,
      p.stdEl,
      el('p', { class: 'hint' }, 'Drag across a plot to zoom into a time window (both plots follow, drawn from the full series); double-click to zoom back out. Click a solver in the legend to hide or show it; hover a plot to read the values.'),
    );
    this.root.append(this.status, controls, plots, this.errors.root);
    this.resize.observe(p.meanEl);
  }

  private async load() {
    this.status.textContent = 'Loading the result…';
    try {
      const res = await this.store.loadOverview(this.coord);
      if (this.destroyed) return;
      this.status.textContent = '';
      this.errors.setSolvers(res.solvers);
      this.renderCoordBar();
      this.rebuild();
      void this.store.ensureFull(this.coord);
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load the result: ${(e as Error).message}`));
    }
  }

  /** Points of the full grid, from the spec's time settings when it spells them out. */
  private expectedPoints(): number {
    const t = this.job.spec?.time;
    return t?.mesh_periods && t?.steps_per_period ? t.mesh_periods * t.steps_per_period + 1 : -1;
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
      await this.store.loadOverview(c);
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load ${c}: ${(e as Error).message}`));
      return;
    }
    if (this.destroyed || c !== this.coord) return;
    this.status.textContent = '';
    this.rebuild();
    void this.store.ensureFull(c);
  }

  private rebuild() {
    this.plots.show(this.coord, this.width());
    this.plotted = this.coord;
    this.renderTable();
  }

  private renderTable() {
    const full = this.store.full.get(this.coord);
    const res = full ?? this.store.overview.get(this.coord);
    if (res) this.errors.render(res, this.coord, !!full);
  }

  private width(): number {
    return Math.max(320, Math.floor(this.plots.meanEl.clientWidth || this.root.clientWidth || 800));
  }
}

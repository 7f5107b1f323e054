// The result view of one succeeded job. It first reads every solver entry without its series (a view cut to
// two time points), then puts together what the job has: the warnings (notices.ts); the series with the
// coordinate picker (series-plots.ts) and the error table (error-table.ts); the quantities of interest
// (qoi-table.ts, qoi-plot.ts); the Sobol indices (sobol.ts); the stability maps (stability.ts); the adaptive
// partition (adaptive.ts); and the downloads.

import { api, csvUrl, Job, resultUrl, SolverResult } from './api';
import { download, getToken } from './auth';
import { AdaptiveView } from './adaptive';
import { ErrorTable } from './error-table';
import { renderNotices } from './notices';
import { QoiPlot } from './qoi-plot';
import { quantityInfo, quantityLabels, renderQoiTables } from './qoi-table';
import { SeriesPlots } from './series-plots';
import { SeriesStore } from './series-store';
import { SobolView } from './sobol';
import { StabilityView } from './stability';
import { describe, el, OUTPUTS, PALETTE } from './units';
import './result.css';

/** Points of the first request, which is for the solver entries, not their series. */
const META_POINTS = 2;

interface Part {
  fit(width: number): void;
  destroy(): void;
}

export class ResultView {
  readonly root: HTMLElement;
  private job: Job;
  private outputs: string[] = [];
  private coord = '';
  private store: SeriesStore;
  private plots: SeriesPlots;
  private errors: ErrorTable;
  private resize: ResizeObserver;
  private destroyed = false;
  private colours = new Map<string, string>();
  private parts: Part[] = [];
  private qoiPlot: QoiPlot | null = null;
  private sobol: SobolView | null = null;
  private stability: StabilityView | null = null;
  private adaptive: AdaptiveView | null = null;
  /** The coordinate the plots show now. */
  private plotted = '';

  private coordBar = el('div', { class: 'segmented', role: 'tablist', 'aria-label': 'coordinate' });
  private status = el('div', { class: 'result-status', 'data-testid': 'result-status' });
  private sections = el('div', { class: 'result-sections' });

  constructor(job: Job) {
    this.job = job;
    const colour = (label: string) => this.colours.get(label) ?? PALETTE[0];
    this.store = new SeriesStore(job.id, this.expectedPoints(), (coord) => {
      if (this.destroyed) return;
      // The mesh-force plot is shaded from the full `separated` series once it is in.
      if (coord === 'separated' && this.coord === 'mesh_force') this.plots.redraw();
      if (coord !== this.coord) return;
      this.renderTable();
      this.plots.redraw();
    });
    this.plots = new SeriesPlots(this.store, `gearuq-${job.id}`, colour);
    this.errors = new ErrorTable(() => this.renderTable(), colour);
    this.root = el('div', { class: 'result-body' }, this.status, this.sections);
    this.resize = new ResizeObserver(() => this.fit());
    this.resize.observe(this.root);
    void this.load();
  }

  destroy() {
    this.destroyed = true;
    this.resize.disconnect();
    this.plots.destroy();
    for (const p of this.parts) p.destroy();
    this.root.remove();
  }

  /** For the end-to-end test: what the plots hold. */
  inspect() {
    const { window, mean, std, solvers, stdCaption, separation } = this.plots.inspect();
    return {
      coord: this.plotted,
      coords: this.outputs,
      reference: this.errors.ref,
      window,
      mean: this.plotted ? mean : null,
      std: this.plotted ? std : null,
      solvers,
      stdCaption,
      separation,
      histogram: this.qoiPlot?.inspect() ?? null,
      sobol: this.sobol?.inspect() ?? null,
      stability: this.stability?.inspect() ?? null,
      adaptive: this.adaptive?.inspect() ?? null,
      status: this.status.textContent ?? '',
    };
  }

  setWindow(w: [number, number] | null) {
    this.plots.setWindow(w);
  }

  private async load() {
    this.status.textContent = 'Loading the result…';
    try {
      const meta = await api.result(this.job.id, [], META_POINTS);
      if (this.destroyed) return;
      meta.solvers.forEach((s, k) => this.colours.set(s.label, PALETTE[k % PALETTE.length]));
      this.status.replaceChildren(this.downloads());
      this.sections.append(renderNotices(meta.solvers, (l) => this.colours.get(l)!));
      const withSeries = meta.solvers.filter((s) => Object.keys(s.series).length > 0);
      // A series that will not load leaves the other sections standing.
      if (withSeries.length) {
        await this.seriesSection(withSeries).catch((e: Error) => this.status.append(el('div', { class: 'alert' }, `Could not load the series: ${e.message}`)));
      }
      if (this.destroyed) return;
      this.quantitiesSection(meta.solvers);
      this.sensitivitySection(meta.solvers);
      this.stabilitySection(meta.solvers);
      this.adaptiveSection(meta.solvers);
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load the result: ${(e as Error).message}`));
    }
  }

  private downloads(): HTMLElement {
    const id = this.job.id;
    const box = el(
      'div',
      { class: 'downloads' },
      el('a', { class: 'button secondary', href: resultUrl(id), download: `gearuq-${id}.json`, 'data-testid': 'download-json' }, 'Download JSON'),
      el('a', { class: 'button secondary', href: csvUrl(id), download: `gearuq-${id}.csv`, 'data-testid': 'download-csv' }, 'Download CSV'),
    );
    // With a token, a plain link would be refused (it cannot send the header): fetch it with the token.
    for (const a of box.querySelectorAll<HTMLAnchorElement>('a')) {
      a.addEventListener('click', (ev) => {
        if (!getToken()) return;
        ev.preventDefault();
        void download(a.href, a.download);
      });
    }
    return box;
  }

  private section(title: string, testid: string, ...children: (Node | null)[]): HTMLElement {
    const s = el('section', { class: 'result-section', 'data-testid': testid }, el('h2', { class: 'section-title' }, title), ...children);
    this.sections.append(s);
    return s;
  }

  /** The series plots and the error table of the solvers that have series. */
  private async seriesSection(solvers: SolverResult[]) {
    const present = new Set(solvers.flatMap((s) => Object.keys(s.series)));
    this.outputs = [...OUTPUTS.filter((o) => present.has(o)), ...[...present].filter((o) => !(OUTPUTS as readonly string[]).includes(o))];
    this.coord = this.outputs[0];
    this.plots.setContact({ backlash: this.job.spec?.model?.mesh_contact === 'backlash', hasSeparated: present.has('separated') });
    this.errors.setSolvers(solvers);
    const reset = el('button', { type: 'button', class: 'secondary small', title: 'show the whole time span (or double-click a plot)' }, 'Reset zoom');
    reset.addEventListener('click', () => this.plots.setWindow(null));
    const out = el('button', { type: 'button', class: 'secondary small', title: 'zoom out by 2' }, 'Zoom out');
    out.addEventListener('click', () => this.plots.zoomOut());
    const p = this.plots;
    this.section(
      'Series over time',
      'series-section',
      el(
        'div',
        { class: 'controls' },
        el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Output'), this.coordBar)),
        el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Time window'), p.zoomNote, out, reset)),
      ),
      el(
        'div',
        { class: 'plots' },
        p.legend,
        p.meanTitle,
        p.meanEl,
        p.shadeNote,
        p.stdTitle,
        p.stdEl,
        el('p', { class: 'hint' }, 'Drag across a plot to zoom into a time window (both plots follow, drawn from the full series); double-click to zoom back out. Click a solver in the legend to hide or show it; hover a plot to read the values.'),
      ),
      this.errors.root,
    );
    this.renderCoordBar();
    await this.loadOverview(this.coord);
    if (this.destroyed) return;
    this.rebuild();
    void this.store.ensureFull(this.coord);
  }

  /** `c`'s overview; for the mesh force also that of `separated`, whose probability shades its plot. */
  private async loadOverview(c: string) {
    const shade = c === 'mesh_force' && this.outputs.includes('separated');
    await Promise.all([this.store.loadOverview(c), shade ? this.store.loadOverview('separated') : null]);
    if (shade) void this.store.ensureFull('separated');
  }

  private quantitiesSection(solvers: SolverResult[]) {
    const labels = quantityLabels(solvers);
    if (!labels.length) return;
    const have = solvers.filter((s) => s.quantities);
    const infos = labels.map((l) => quantityInfo(l, this.job.spec, have));
    this.qoiPlot = new QoiPlot(have, infos, (l) => this.colours.get(l)!);
    this.parts.push(this.qoiPlot);
    this.section('Quantities of interest', 'qoi-section', renderQoiTables(have, infos, (l) => this.colours.get(l)!), this.qoiPlot.root);
    this.qoiPlot.start(this.width());
  }

  private sensitivitySection(solvers: SolverResult[]) {
    const have = solvers.filter((s) => s.sensitivity);
    if (!have.length) return;
    this.sobol = new SobolView(have, (l) => this.colours.get(l)!);
    this.section('Sensitivity', 'sobol-section', this.sobol.root);
  }

  private stabilitySection(solvers: SolverResult[]) {
    const have = solvers.filter((s) => s.stability);
    if (!have.length) return;
    this.stability = new StabilityView(have, (l) => this.colours.get(l)!);
    this.parts.push(this.stability);
    this.section('Stability', 'stability-section', this.stability.root);
    this.stability.start(this.width());
  }

  private adaptiveSection(solvers: SolverResult[]) {
    const have = solvers.filter((s) => s.elements?.length);
    if (!have.length) return;
    const parameters = (this.job.spec?.uncertain ?? []).map((u) => u.parameter);
    this.adaptive = new AdaptiveView(have, parameters, (l) => this.colours.get(l)!);
    this.parts.push(this.adaptive);
    this.section('Adaptive refinement', 'adaptive-section', this.adaptive.root);
    this.adaptive.start(this.width());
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
          { type: 'button', role: 'tab', class: c === this.coord ? 'on' : '', 'aria-selected': c === this.coord ? 'true' : 'false', title: describe(c, this.job.spec?.model?.mesh_contact === 'backlash'), 'data-coord': c },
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
    const note = el('span', { class: 'hint' }, ' Loading…');
    this.status.append(note);
    try {
      await this.loadOverview(c);
    } catch (e) {
      note.replaceWith(el('div', { class: 'alert' }, `Could not load ${c}: ${(e as Error).message}`));
      return;
    } finally {
      note.remove();
    }
    if (this.destroyed || c !== this.coord) return;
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
    return Math.max(320, Math.floor(this.sections.clientWidth || this.root.clientWidth || 800));
  }

  private fit() {
    const w = this.width();
    this.plots.fit(w);
    for (const p of this.parts) p.fit(w);
  }
}

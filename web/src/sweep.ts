// The result view of a sweep job: each quantity against the swept parameter, mean with std and quantile bands
// per solver, log axes where they help, a hover readout, diverged points shaded, and the speeds where a mesh
// harmonic meets a natural frequency of the nominal gear marked.

import uPlot from 'uplot';
import { csvUrl, Job, request, resultUrl } from './api';
import { download, getToken } from './auth';
import { allPositive, Curve, curveOf, SweepJobResult, SweepSolver, wantsLog } from './sweep-data';
import { el, fmtNum, PALETTE, withAlpha } from './units';

export class SweepView {
  readonly root: HTMLElement;
  private job: Job;
  private result: SweepJobResult | null = null;
  private quantity = '';
  private logX = false;
  private logY = false;
  private plot: uPlot | null = null;
  private curves: Curve[] = [];
  private resize: ResizeObserver;
  private destroyed = false;

  private quantityBar = el('div', { class: 'segmented', role: 'tablist', 'aria-label': 'quantity' });
  private logXBox = el('input', { type: 'checkbox', 'data-testid': 'sweep-logx' }) as HTMLInputElement;
  private logYBox = el('input', { type: 'checkbox', 'data-testid': 'sweep-logy' }) as HTMLInputElement;
  private plotEl = el('div', { class: 'plot', 'data-testid': 'plot-sweep' });
  private readout = el('div', { class: 'legend', 'data-testid': 'sweep-readout' });
  private notes = el('div', { class: 'hint', 'data-testid': 'sweep-notes' });
  private status = el('div', { class: 'result-status' });

  constructor(job: Job) {
    this.job = job;
    this.root = el('div', { class: 'result-body' });
    this.resize = new ResizeObserver(() => this.fit());
    this.layout();
    void this.load();
  }

  destroy() {
    this.destroyed = true;
    this.resize.disconnect();
    this.plot?.destroy();
    this.root.remove();
  }

  /** For the end-to-end test: what the plot holds. */
  inspect() {
    const u = this.plot;
    return {
      sweep: true,
      quantity: this.quantity,
      logX: this.logX,
      logY: this.logY,
      points: u ? u.data[0]?.length ?? 0 : 0,
      series: u ? u.data.length - 1 : 0,
      resonances: this.markers().length,
    };
  }

  private layout() {
    const id = this.job.id;
    const downloads = el(
      'div',
      { class: 'downloads' },
      el('a', { class: 'button secondary', href: resultUrl(id), download: `gearuq-${id}.json`, 'data-testid': 'download-json' }, 'Download JSON'),
      el('a', { class: 'button secondary', href: csvUrl(id), download: `gearuq-${id}.csv`, 'data-testid': 'download-csv' }, 'Download CSV'),
    );
    for (const a of downloads.querySelectorAll<HTMLAnchorElement>('a')) {
      a.addEventListener('click', (ev) => {
        if (!getToken()) return;
        ev.preventDefault();
        void download(a.href, a.download);
      });
    }
    for (const [box, set] of [
      [this.logXBox, (v: boolean) => (this.logX = v)],
      [this.logYBox, (v: boolean) => (this.logY = v)],
    ] as const) {
      box.addEventListener('change', () => {
        set(box.checked);
        this.rebuild();
      });
    }
    const controls = el(
      'div',
      { class: 'controls' },
      el('div', { class: 'controls-row' }, el('div', { class: 'control' }, el('span', { class: 'control-label' }, 'Quantity'), this.quantityBar), downloads),
      el(
        'div',
        { class: 'controls-row' },
        el('label', { class: 'inline' }, this.logXBox, ' log x'),
        el('label', { class: 'inline' }, this.logYBox, ' log y'),
      ),
    );
    const plots = el(
      'div',
      { class: 'plots' },
      this.readout,
      this.plotEl,
      el('p', { class: 'hint' }, 'Mean (line), mean ± std (dark band) and the 5–95 % quantiles (light band) per solver. Dashed lines: where a mesh harmonic h meets a natural frequency of the nominal gear. Red: points whose run diverged. Drag to zoom, double-click to zoom out, hover to read the values.'),
      this.notes,
    );
    this.root.append(this.status, controls, plots);
    this.resize.observe(this.plotEl);
  }

  private async load() {
    this.status.textContent = 'Loading the result…';
    try {
      const res = await request<SweepJobResult>('GET', resultUrl(this.job.id));
      if (this.destroyed) return;
      this.result = res;
      this.status.textContent = '';
      const first = res.solvers.find((s) => s.sweep)?.sweep;
      if (!first) throw new Error('the result has no sweep');
      // The service's JSON objects come back with their keys sorted, so the spec's first quantity is not the
      // first key: open on rms(dte), the curve designers look at first, when the job has it.
      const keys = Object.keys(first.quantities);
      this.quantity = keys.includes('rms(dte)') ? 'rms(dte)' : (keys[0] ?? '');
      this.logX = wantsLog(first.values);
      this.logXBox.checked = this.logX;
      this.logXBox.disabled = !allPositive(first.values);
      this.renderQuantityBar();
      this.renderNotes();
      this.rebuild();
    } catch (e) {
      this.status.replaceChildren(el('div', { class: 'alert' }, `Could not load the result: ${(e as Error).message}`));
    }
  }

  private solvers(): SweepSolver[] {
    return (this.result?.solvers ?? []).filter((s) => s.sweep);
  }

  private renderQuantityBar() {
    const names = Object.keys(this.solvers()[0]?.sweep?.quantities ?? {});
    this.quantityBar.replaceChildren(
      ...names.map((q) => {
        const on = q === this.quantity;
        const b = el('button', { type: 'button', role: 'tab', class: on ? 'on' : '', 'aria-selected': on ? 'true' : 'false', 'data-quantity': q }, q);
        b.addEventListener('click', () => {
          this.quantity = q;
          this.renderQuantityBar();
          this.rebuild();
        });
        return b;
      }),
    );
  }

  private renderNotes() {
    const sw = this.solvers()[0]?.sweep;
    if (!sw) return;
    const f = sw.natural_frequencies_hz[0] ?? [];
    const lines = [`Natural frequencies of the nominal gear: ${f.map((x) => `${fmtNum(x, 4)} Hz`).join(', ')}.`];
    for (const s of this.solvers()) {
      for (const w of s.warnings ?? []) lines.push(`${s.label}: ${w}`);
    }
    this.notes.replaceChildren(...lines.map((l) => el('div', {}, l)));
  }

  /** The resonances inside the plotted range. */
  private markers() {
    return this.solvers()[0]?.sweep?.resonances ?? [];
  }

  private rebuild() {
    this.plot?.destroy();
    this.plot = null;
    const solvers = this.solvers();
    const sw = solvers[0]?.sweep;
    if (!sw || !this.quantity) return;
    const means = solvers.flatMap((s) => s.sweep?.quantities[this.quantity]?.mean ?? []);
    if (this.logY && !allPositive(means)) this.logY = false;
    this.logYBox.checked = this.logY;
    this.logYBox.disabled = !allPositive(means);
    this.curves = solvers.map((s) => curveOf(s, this.quantity, this.logY)).filter((c): c is Curve => c !== null);
    const data: (number | null)[][] = [sw.values];
    const series: uPlot.Series[] = [{ label: sw.parameter }];
    const bands: uPlot.Band[] = [];
    this.curves.forEach((c, i) => {
      const color = PALETTE[i % PALETTE.length];
      const edge = (label: string, values: (number | null)[]) => {
        data.push(values);
        series.push({ label, stroke: withAlpha(color, 0.35), width: 1, points: { show: false } });
        return data.length - 1;
      };
      if (c.qLow && c.qHigh && c.qKeys) {
        const hi = edge(`${c.label} q${c.qKeys[1]}`, c.qHigh);
        const lo = edge(`${c.label} q${c.qKeys[0]}`, c.qLow);
        bands.push({ series: [hi, lo], fill: withAlpha(color, 0.12) });
      }
      const hi = edge(`${c.label} +std`, c.stdHigh);
      const lo = edge(`${c.label} -std`, c.stdLow);
      bands.push({ series: [hi, lo], fill: withAlpha(color, 0.25) });
      data.push(c.mean);
      series.push({ label: `${c.label} mean`, stroke: color, width: 2, points: { show: true, size: 4 } });
    });
    const opts: uPlot.Options = {
      width: Math.max(320, this.plotEl.clientWidth),
      height: 380,
      scales: { x: { time: false, distr: this.logX ? 3 : 1 }, y: { distr: this.logY ? 3 : 1 } },
      axes: [
        { label: sw.parameter, values: (_u, splits) => splits.map((v) => fmtNum(v, 4)) },
        { label: this.quantity, size: 70, values: (_u, splits) => splits.map((v) => fmtNum(v, 3)) },
      ],
      series,
      bands,
      legend: { show: false },
      cursor: { drag: { x: true, y: false } },
      hooks: {
        draw: [(u) => this.drawMarks(u)],
        setCursor: [(u) => this.showReadout(u.cursor.idx ?? null)],
      },
    };
    this.plot = new uPlot(opts, data as uPlot.AlignedData, this.plotEl);
    this.showReadout(null);
  }

  /** Diverged points shaded red; resonance speeds as dashed lines labelled with the harmonic and frequency. */
  private drawMarks(u: uPlot) {
    const sw = this.solvers()[0]?.sweep;
    if (!sw) return;
    const ctx = u.ctx;
    const { top, height } = u.bbox;
    const x = (v: number) => u.valToPos(v, 'x', true);
    ctx.save();
    const diverged = sw.values.map((_, i) => this.curves.some((c) => c.diverged[i]));
    ctx.fillStyle = 'rgba(213, 0, 0, 0.12)';
    sw.values.forEach((v, i) => {
      if (!diverged[i]) return;
      const left = i > 0 ? x((sw.values[i - 1] + v) / 2) : x(v) - 4;
      const right = i + 1 < sw.values.length ? x((sw.values[i + 1] + v) / 2) : x(v) + 4;
      ctx.fillRect(left, top, right - left, height);
    });
    ctx.setLineDash([5, 4]);
    ctx.strokeStyle = '#666';
    ctx.fillStyle = '#444';
    ctx.font = `${Math.round(11 * devicePixelRatio)}px sans-serif`;
    for (const r of this.markers()) {
      const px = x(r.value);
      if (!Number.isFinite(px) || px < u.bbox.left || px > u.bbox.left + u.bbox.width) continue;
      ctx.beginPath();
      ctx.moveTo(px, top);
      ctx.lineTo(px, top + height);
      ctx.stroke();
      ctx.fillText(`${r.harmonic}× ${fmtNum(r.frequency_hz, 4)} Hz`, px + 3, top + 12 * devicePixelRatio);
    }
    ctx.restore();
  }

  private showReadout(idx: number | null) {
    const sw = this.solvers()[0]?.sweep;
    if (!sw) return;
    if (idx === null || idx < 0 || idx >= sw.values.length) {
      this.readout.replaceChildren(el('span', {}, `Hover the plot to read ${this.quantity} at each ${sw.parameter}.`));
      return;
    }
    const rows = this.curves.map((c, i) => {
      const color = PALETTE[i % PALETTE.length];
      const text = c.diverged[idx]
        ? 'diverged'
        : `${fmtNum(c.mean[idx])} ± ${fmtNum((c.stdHigh[idx] ?? 0) - (c.mean[idx] ?? 0))}` +
          (c.qLow && c.qHigh && c.qKeys ? `, q${c.qKeys[0]}–q${c.qKeys[1]} [${fmtNum(c.qLow[idx])}, ${fmtNum(c.qHigh[idx])}]` : '');
      return el('span', { class: 'legend-item', style: `color: ${color}` }, `${c.label}: ${text}`);
    });
    this.readout.replaceChildren(el('strong', {}, `${sw.parameter} = ${fmtNum(sw.values[idx], 5)}`), ...rows);
  }

  private fit() {
    if (this.plot) this.plot.setSize({ width: Math.max(320, this.plotEl.clientWidth), height: 380 });
  }
}

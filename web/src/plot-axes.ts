// What every uPlot of the dashboard shares: tick labels with enough decimals, the axis look, and the
// index window of a sorted grid.

import uPlot from 'uplot';

/** Decimals that tell ticks `incr` apart (uPlot's default stops at 3, too few for a zoomed time axis). */
function decimals(incr: number): number {
  const s = String(Number(incr.toPrecision(6)));
  const e = /e-(\d+)$/.exec(s);
  if (e) return Number(e[1]) + (s.split('e')[0].split('.')[1]?.length ?? 0);
  return s.split('.')[1]?.length ?? 0;
}

export function tickValues(_u: uPlot, splits: number[], _axis: number, _space: number, incr: number): string[] {
  const d = Math.min(12, decimals(incr));
  return splits.map((v) => (v === null || v === undefined ? '' : (Math.abs(v) < incr / 1e6 ? 0 : v).toFixed(d)));
}

/** The horizontal axis, labelled `label`. */
export const xAxis = (label: string): uPlot.Axis => ({
  label,
  labelSize: 22,
  stroke: '#445',
  grid: { stroke: '#eceff4' },
  ticks: { stroke: '#d5dae3' },
  values: tickValues,
});

/** The vertical axis, labelled `label`. */
export const yAxis = (label: string): uPlot.Axis => ({
  label,
  labelSize: 22,
  size: 64,
  values: tickValues,
  stroke: '#445',
  grid: { stroke: '#eceff4' },
  ticks: { stroke: '#d5dae3' },
});

/** Indices `[lo, hi)` of the sorted `t` inside `[a, b]`, one point beyond each end. */
export function windowIndices(t: number[], a: number, b: number): [number, number] {
  const lower = (x: number) => {
    let lo = 0;
    let hi = t.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (t[mid] < x) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  };
  const lo = Math.max(0, lower(a) - 1);
  const hi = Math.min(t.length, lower(b) + 1);
  return [lo, hi];
}

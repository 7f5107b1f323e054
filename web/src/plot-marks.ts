// Marks drawn over a uPlot's plotting area in its `draw` hook: shaded x intervals, vertical lines at x values
// and a horizontal line at a y value, each optionally labelled.

import uPlot from 'uplot';

export interface Shade {
  from: number;
  to: number;
  fill: string;
}

export interface Rule {
  at: number;
  stroke: string;
  label?: string;
  dash?: number[];
}

/** Fills each interval over the plot's height (clipped to the plotting area). */
export function shadeX(u: uPlot, shades: Shade[]) {
  const { ctx, bbox } = u;
  ctx.save();
  for (const s of shades) {
    const a = Math.max(bbox.left, u.valToPos(s.from, 'x', true));
    const b = Math.min(bbox.left + bbox.width, u.valToPos(s.to, 'x', true));
    if (!(b > a - 1)) continue;
    ctx.fillStyle = s.fill;
    ctx.fillRect(a, bbox.top, Math.max(1, b - a), bbox.height);
  }
  ctx.restore();
}

/** Vertical lines at x values inside the plotting area; returns how many were drawn. */
export function rulesX(u: uPlot, rules: Rule[]): number {
  const { ctx, bbox } = u;
  const px = devicePixelRatio || 1;
  let drawn = 0;
  ctx.save();
  ctx.font = `${11 * px}px system-ui, sans-serif`;
  for (const r of rules) {
    const x = u.valToPos(r.at, 'x', true);
    if (!(x >= bbox.left - 0.5 && x <= bbox.left + bbox.width + 0.5)) continue;
    ctx.strokeStyle = r.stroke;
    ctx.lineWidth = 1.5 * px;
    ctx.setLineDash((r.dash ?? [6, 4]).map((d) => d * px));
    ctx.beginPath();
    ctx.moveTo(x, bbox.top);
    ctx.lineTo(x, bbox.top + bbox.height);
    ctx.stroke();
    if (r.label) label(ctx, r.label, x + 4 * px, bbox.top + 12 * px, r.stroke, px);
    drawn++;
  }
  ctx.restore();
  return drawn;
}

/** A horizontal line at y (scale `y`) when it lies inside the plotting area. */
export function ruleY(u: uPlot, r: Rule): boolean {
  const { ctx, bbox } = u;
  const px = devicePixelRatio || 1;
  const y = u.valToPos(r.at, 'y', true);
  if (!(y >= bbox.top - 0.5 && y <= bbox.top + bbox.height + 0.5)) return false;
  ctx.save();
  ctx.strokeStyle = r.stroke;
  ctx.lineWidth = 1.5 * px;
  ctx.setLineDash((r.dash ?? [6, 4]).map((d) => d * px));
  ctx.beginPath();
  ctx.moveTo(bbox.left, y);
  ctx.lineTo(bbox.left + bbox.width, y);
  ctx.stroke();
  if (r.label) {
    ctx.font = `${11 * px}px system-ui, sans-serif`;
    const w = ctx.measureText(r.label).width;
    label(ctx, r.label, bbox.left + bbox.width - 6 * px - w, y - 4 * px, r.stroke, px);
  }
  ctx.restore();
  return true;
}

/** Text on a light backing, readable over the curves. */
function label(ctx: CanvasRenderingContext2D, text: string, x: number, y: number, colour: string, px: number) {
  // uPlot leaves its axis labels' alignment on the context.
  ctx.textAlign = 'left';
  ctx.textBaseline = 'alphabetic';
  const w = ctx.measureText(text).width;
  ctx.setLineDash([]);
  ctx.fillStyle = 'rgba(255, 255, 255, 0.85)';
  ctx.fillRect(x - 2 * px, y - 10 * px, w + 4 * px, 13 * px);
  ctx.fillStyle = colour;
  ctx.fillText(text, x, y);
}

/** Maximal runs `[t[i], t[j]]` of consecutive indices where `below(i)` holds. */
export function runs(t: ArrayLike<number>, below: (i: number) => boolean): [number, number][] {
  const out: [number, number][] = [];
  let start = -1;
  for (let i = 0; i < t.length; i++) {
    if (below(i)) {
      if (start < 0) start = i;
    } else if (start >= 0) {
      out.push([t[start], t[i - 1]]);
      start = -1;
    }
  }
  if (start >= 0) out.push([t[start], t[t.length - 1]]);
  return out;
}

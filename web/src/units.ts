// Coordinates and gear quantities of ../../docs/MODEL.md, their units, and number formatting.

export const COORDS = ['x1', 'y1', 'x2', 'y2', 'theta11', 'theta12', 'theta21', 'theta22'] as const;
/** Every series a job may report, in the order the result lists them: the coordinates, then the gear quantities. */
export const OUTPUTS = [...COORDS, 'dte', 'mesh_force', 'separated'] as const;

const DESCRIPTION: Record<string, string> = {
  x1: 'block 1 (motor wheel 11 + pinion 12), translation x',
  y1: 'block 1 (motor wheel 11 + pinion 12), translation y',
  x2: 'block 2 (gear 21 + receiving wheel 22), translation x',
  y2: 'block 2 (gear 21 + receiving wheel 22), translation y',
  theta11: 'rotation of the motor wheel 11',
  theta12: 'rotation of the pinion 12',
  theta21: 'rotation of the gear 21',
  theta22: 'rotation of the receiving wheel 22',
  dte: 'dynamic transmission error along the line of action',
  mesh_force: 'mesh force, static part included (teeth separate below 0)',
  separated: 'whether the teeth are apart (mesh deflection below 0): its mean is the probability',
};

/** The backlash mesh's force is k h(δ): 0 while the teeth are apart, negative only on back-side contact. */
const BACKLASH_FORCE = 'mesh force k h(δ), static part included (0 while the teeth are apart, below 0 on back-side contact)';

/** What a series is; `backlash` when the job's mesh is the backlash one, whose mesh force reads differently. */
export const describe = (coord: string, backlash = false) =>
  backlash && coord === 'mesh_force' ? BACKLASH_FORCE : (DESCRIPTION[coord] ?? coord);

/** Whether a series is a dynamic component (the coordinates, dte) or a whole value (mesh_force). */
export const isTotal = (coord: string) => coord === 'mesh_force';

/** SI base unit of a series: N for the mesh force, rad for rotations, m for translations and dte, none for `separated` (0 or 1). */
export const baseUnit = (coord: string) =>
  coord === 'separated' ? '' : coord === 'mesh_force' ? 'N' : coord.startsWith('theta') ? 'rad' : 'm';

/** A display unit (with an SI prefix) that puts `maxAbs` between 1 and 1000. */
export function displayUnit(coord: string, maxAbs: number): { unit: string; factor: number } {
  return prefixed(baseUnit(coord), maxAbs);
}

/** Unit of a quantity of interest of `output`: its series' unit, none for the ratios and fractions. */
export const quantityUnit = (output: string) => (output === 'dynamic_factor' || output === 'contact_loss' ? '' : baseUnit(output));

/** `base` with the SI prefix that puts `maxAbs` between 1 and 1000 (no prefix for a dimensionless number). */
export function prefixed(base: string, maxAbs: number): { unit: string; factor: number } {
  if (!base) return { unit: '', factor: 1 };
  const steps: [number, string][] = [
    [1, ''],
    [1e3, 'm'],
    [1e6, 'µ'],
    [1e9, 'n'],
    [1e12, 'p'],
  ];
  if (!(maxAbs > 0) || !Number.isFinite(maxAbs)) return { unit: base, factor: 1 };
  for (const [factor, prefix] of steps) {
    if (maxAbs * factor >= 1) return { unit: prefix + base, factor };
  }
  const [factor, prefix] = steps[steps.length - 1];
  return { unit: prefix + base, factor };
}

export function fmtNum(v: number | null | undefined, digits = 3): string {
  if (v === null || v === undefined || !Number.isFinite(v)) return '–';
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(digits - 1).replace('e', 'e');
  return Number(v.toPrecision(digits)).toString();
}

export function fmtPct(v: number | null | undefined): string {
  if (v === null || v === undefined || !Number.isFinite(v)) return '–';
  const p = v * 100;
  if (p >= 100) return `${p.toFixed(0)} %`;
  if (p >= 10) return `${p.toFixed(1)} %`;
  if (p >= 0.01) return `${p.toFixed(2)} %`;
  return `${v.toExponential(1)}`;
}

export function fmtSeconds(s: number | null | undefined): string {
  if (s === null || s === undefined || !Number.isFinite(s)) return '–';
  if (s < 1e-3) return `${(s * 1e6).toFixed(0)} µs`;
  if (s < 1) return `${(s * 1e3).toFixed(s < 0.01 ? 2 : 1)} ms`;
  if (s < 120) return `${s.toFixed(s < 10 ? 2 : 1)} s`;
  const m = Math.floor(s / 60);
  return `${m} min ${Math.round(s - 60 * m)} s`;
}

export function fmtTime(iso: string | null | undefined): string {
  if (!iso) return '–';
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  const today = new Date();
  const sameDay = d.toDateString() === today.toDateString();
  const hms = d.toLocaleTimeString([], { hour: '2-digit', minute: '2-digit', second: '2-digit', hour12: false });
  return sameDay ? hms : `${d.toLocaleDateString([], { month: 'short', day: 'numeric' })} ${hms}`;
}

export function duration(a: string | null | undefined, b: string | null | undefined): number | null {
  if (!a) return null;
  const t0 = new Date(a).getTime();
  const t1 = b ? new Date(b).getTime() : Date.now();
  return Number.isFinite(t0) && Number.isFinite(t1) ? Math.max(0, (t1 - t0) / 1000) : null;
}

/** Okabe–Ito, readable for colour-blind people, dark enough on white. */
export const PALETTE = ['#0072B2', '#D55E00', '#009E73', '#CC79A7', '#E69F00', '#56B4E9', '#7a5195', '#444444'];

export function withAlpha(hex: string, alpha: number): string {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

export function el<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  attrs: Record<string, string | number | boolean | undefined> = {},
  ...children: (Node | string | null | undefined | false)[]
): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === false) continue;
    if (k === 'class') e.className = String(v);
    else if (k === 'text') e.textContent = String(v);
    else e.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children) if (c !== null && c !== undefined && c !== false) e.append(c);
  return e;
}

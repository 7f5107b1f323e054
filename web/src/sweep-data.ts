// A sweep result as the sweep view draws it: the types of a solver entry's `sweep` (docs/API.md) and the
// arrays of one quantity's curve, mean with std and quantile bands per solver.

export interface SweepQuantity {
  mean: (number | null)[];
  std: (number | null)[];
  quantiles: Record<string, (number | null)[]>;
}

export interface Resonance {
  value: number;
  harmonic: number;
  frequency_hz: number;
  mode: number;
}

export interface Sweep {
  parameter: string;
  values: number[];
  diverged: boolean[];
  quantities: Record<string, SweepQuantity>;
  mesh_frequency_hz: number[];
  natural_frequencies_hz: number[][];
  resonances: Resonance[];
}

export interface SweepSolver {
  label: string;
  method: string;
  elapsed_s: number;
  runs?: number;
  warnings?: string[];
  sweep?: Sweep;
}

export interface SweepJobResult {
  job_id: string;
  solvers: SweepSolver[];
}

/** One solver's curve of one quantity: mean, mean +- std, and the widest quantile pair around the median. */
export interface Curve {
  label: string;
  mean: (number | null)[];
  stdLow: (number | null)[];
  stdHigh: (number | null)[];
  qLow: (number | null)[] | null;
  qHigh: (number | null)[] | null;
  /** The probabilities of qLow and qHigh, as keyed ("0.05", "0.95"). */
  qKeys: [string, string] | null;
  diverged: boolean[];
}

/** The quantile pair a band shows: 0.05 and 0.95 when there, else the outermost pair. */
export function bandKeys(quantiles: Record<string, unknown>): [string, string] | null {
  if ('0.05' in quantiles && '0.95' in quantiles) return ['0.05', '0.95'];
  const keys = Object.keys(quantiles).sort((a, b) => Number(a) - Number(b));
  return keys.length >= 2 ? [keys[0], keys[keys.length - 1]] : null;
}

/** The curve of quantity `q` of a solver; with `positive` (a log axis), band edges at or below 0 are lifted. */
export function curveOf(s: SweepSolver, q: string, positive: boolean): Curve | null {
  const sw = s.sweep;
  const stats = sw?.quantities[q];
  if (!sw || !stats) return null;
  const lift = (v: number | null, m: number | null) => (v === null || m === null ? v : positive && v <= 0 ? m / 10 : v);
  const keys = bandKeys(stats.quantiles);
  return {
    label: s.label,
    mean: stats.mean,
    stdLow: stats.mean.map((m, i) => lift(m === null || stats.std[i] === null ? null : m - (stats.std[i] as number), m)),
    stdHigh: stats.mean.map((m, i) => (m === null || stats.std[i] === null ? null : m + (stats.std[i] as number))),
    qLow: keys ? stats.quantiles[keys[0]].map((v, i) => lift(v, stats.mean[i])) : null,
    qHigh: keys ? stats.quantiles[keys[1]] : null,
    qKeys: keys,
    diverged: sw.diverged,
  };
}

/** Whether a log axis helps: positive values spanning a factor of 20 or more. */
export function wantsLog(values: (number | null)[]): boolean {
  const v = values.filter((x): x is number => x !== null);
  if (!v.length || v.some((x) => x <= 0)) return false;
  return Math.max(...v) / Math.min(...v) >= 20;
}

/** Whether every value is positive (a log axis is possible). */
export function allPositive(values: (number | null)[]): boolean {
  return values.every((x) => x === null || x > 0);
}
